//! Helpers shared by several modules of this binary: the measured records of
//! `examples/measured`, split into an estimation and a validation part.

use washout_ident::IoData;

/// A measured record of `examples/measured` (file `name`, columns u and y), split after
/// `cut(N)` samples: the first part estimates, the rest validates.
pub fn measured_split(name: &str, cut: fn(usize) -> usize) -> (Vec<IoData>, Vec<IoData>) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../examples/measured")
        .join(name);
    let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
    let d = washout_ident::csvio::read_csv(&path, &s(&["u"]), &s(&["y"]), None).unwrap();
    let k = cut(d.len());
    (vec![d.slice(0, k).unwrap()], vec![d.slice(k, d.len()).unwrap()])
}

/// The split of `bench/ident_vs_peers.py`: the first ⌊2N/3⌋ samples estimate, the rest validate.
pub fn bench_split(name: &str) -> (Vec<IoData>, Vec<IoData>) {
    measured_split(name, |n| 2 * n / 3)
}
