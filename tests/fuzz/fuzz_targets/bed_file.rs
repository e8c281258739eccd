//! The bed-file reader never panics, and whatever it accepts can be
//! measured, verified, rendered and written back without panicking.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(bed) = granpack::io::json::read(data) else { return };
    if bed.disks.len() > 2000 {
        return;
    }
    let _ = granpack::metrics::measure(&bed);
    let _ = granpack::verify::verify(&bed, &Default::default());
    let mut out = Vec::new();
    granpack::io::svg::write(&bed, &Default::default(), &mut out).unwrap();
    out.clear();
    granpack::io::json::write(&bed, &mut out).unwrap();
    assert_eq!(granpack::io::json::read(&out).unwrap(), bed, "round trip");
});
