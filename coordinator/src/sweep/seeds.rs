//! Job identity and seeds: the canonical text of a point and the seed of
//! each replica (see the module documentation of `sweep`).

use granflux_format::RunSpec;

/// Canonical text of a point (seed excluded): every parameter, shortest
/// round-trip float formatting.
pub(crate) fn canonical(spec: &RunSpec) -> String {
    let mut s = format!(
        "engine={} alpha={} n={} density={} tau={} sample_interval={} relax={}",
        spec.engine.as_str(),
        spec.alpha,
        spec.n,
        spec.density,
        spec.tau,
        spec.sample_interval,
        spec.relax
    );
    if let Some(d) = spec.engine.dsmc() {
        s.push_str(&format!(" f={} cells={} dt={} collisions={}", d.f, d.cells, d.dt, d.scheme.as_str()));
    }
    s
}

/// FNV-1a, 64 bit.
fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// SplitMix64 finaliser.
fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The seed of replica `replica` of a point (see the module docs).
pub(crate) fn job_seed(sweep_seed: u64, spec: &RunSpec, replica: u32) -> u64 {
    let text = format!("{} replica={replica}", canonical(spec));
    splitmix64(sweep_seed ^ fnv1a64(text.as_bytes()))
}
