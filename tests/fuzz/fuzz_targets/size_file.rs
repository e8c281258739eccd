//! The radius / sieve-curve file parser and the sampler built on it never
//! panic, and every radius drawn lies in the resolved [rmin, rmax].
#![no_main]
use libfuzzer_sys::fuzz_target;
use rand::SeedableRng;

fuzz_target!(|data: &[u8]| {
    let path = std::path::Path::new("fuzz.csv");
    let Ok(file) = granpack::sizes::parse_size_file(data, path) else { return };
    let settings = granpack::sizes::SizeSettings { dist: granpack::sizes::DistKind::File, ..Default::default() };
    if let Ok(sampler) = granpack::sizes::SizeSampler::from_file(&settings, file) {
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        for _ in 0..16 {
            let r = sampler.sample(&mut rng).unwrap();
            assert!(r.is_finite() && r >= sampler.rmin() && r <= sampler.rmax(), "{r}");
        }
    }
});
