//! Stage 1 on arbitrary radius sequences (ratio up to 1000:1) and widths:
//! either every disk is placed with the invariants holding, or a clear error.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if data.len() < 4 {
        return;
    }
    let repose = [30.0, 90.0, 0.0, 45.0][(data[0] % 4) as usize];
    let sweep = data[1] & 1 == 1;
    // Radii from 16-bit words: 1e-5 .. 1e-2 m, log-spaced.
    let radii: Vec<f64> = data[4..]
        .chunks_exact(2)
        .take(600)
        .map(|c| 1e-5 * 1000f64.powf(u16::from_le_bytes([c[0], c[1]]) as f64 / 65535.0))
        .collect();
    if radii.is_empty() {
        return;
    }
    let rmax = radii.iter().copied().fold(0.0, f64::max);
    let rmin = radii.iter().copied().fold(f64::INFINITY, f64::min);
    // Width from exactly one diameter up to 40 diameters.
    let width = 2.0 * rmax * (1.0 + 39.0 * data[2] as f64 / 255.0);
    let settings = granpack::front::PackingSettings {
        repose_deg: repose,
        order: if sweep { granpack::front::Order::Sweep } else { granpack::front::Order::Lowest },
        ..Default::default()
    };
    match granpack::front::pack(width, rmax, granpack::front::Radii::List(&radii), &settings, 0.5 * (rmin + rmax)) {
        Ok(p) => {
            assert_eq!(p.xy.len(), radii.len());
            if let Err(e) = p.check_invariants(repose) {
                panic!("{e}");
            }
        }
        Err(granpack::Error::Placement(_)) => {}
        Err(e) => panic!("unexpected error {e}"),
    }
});
