//! The model-file parser (`washout_core::format`) on random bytes and on near-valid texts:
//! never a panic, an error in one line, and a model that round-trips when it parses.

use proptest::prelude::*;
use washout_core::format::ModelFile;

const SEEDS: [&str; 4] = [
    r#"{"a": [[1.0862, 0.02], [0.0, 0.9206]], "b": [[0.0], [0.02]], "c": [[1.0, 0.0]], "d": [[0.0]], "dt": 0.02}"#,
    r#"{"a": [], "b": [], "c": [], "d": [[2.0, 1.0]]}"#,
    r#"{"a": [[0.9]], "b": [[1.0]], "c": [[1.0]], "d": [[0.0]], "dt": 0.02, "k": [[0.1]], "noise_cov": [[0.01]],
        "f": [[-0.5]], "l": [[-0.3]], "kind": "washout", "margins": {"modulus_margin": 0.5, "warnings": ["w"]}}"#,
    r#"{"a": [[-1.0, 0.0], [0.0, -2.0]], "b": [[1.0, 0.0], [0.0, 1.0]], "c": [[1.0, 1.0]], "d": [[0.0, 0.0]], "dt": null}"#,
];

/// Bytes a JSON model is made of, to insert.
const ALPHABET: &[u8] = b"{}[],:\"0123456789.eE-+ nulltrfsaNIbcdkfl_\\";

fn near_valid() -> impl Strategy<Value = Vec<u8>> {
    let edits = prop::collection::vec((any::<usize>(), 0u8..5, any::<u8>()), 1..8);
    (0..SEEDS.len(), edits).prop_map(|(s, edits)| {
        let mut b = SEEDS[s].as_bytes().to_vec();
        for (at, kind, byte) in edits {
            let i = at % (b.len() + 1);
            match kind {
                0 if i < b.len() => {
                    b.remove(i);
                }
                1 => b.insert(i, ALPHABET[byte as usize % ALPHABET.len()]),
                2 if i < b.len() => b[i] = byte,
                3 => {
                    // Duplicate a slice (repeated keys, longer rows).
                    let j = (i + byte as usize).min(b.len());
                    let piece = b[i..j].to_vec();
                    b.splice(i..i, piece);
                }
                _ => b.truncate(i),
            }
        }
        b
    })
}

fn check(bytes: &[u8]) -> Result<(), TestCaseError> {
    let text = String::from_utf8_lossy(bytes);
    match ModelFile::from_json(&text) {
        Ok(m) => {
            let s = &m.system;
            prop_assert!(s.ninputs() >= 1 && s.noutputs() >= 1);
            prop_assert!(s.nstates() <= washout_core::format::MAX_STATES);
            let back = ModelFile::from_json(&m.to_json());
            prop_assert_eq!(back, Ok(m));
        }
        Err(e) => {
            let line = e.to_string();
            prop_assert!(!line.is_empty() && !line.contains('\n'), "{line:?}");
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 4000, failure_persistence: None, rng_seed: proptest::test_runner::RngSeed::Fixed(4), ..ProptestConfig::default() })]

    #[test]
    fn random_bytes(bytes in prop::collection::vec(any::<u8>(), 0..200)) {
        check(&bytes)?;
    }

    #[test]
    fn near_valid_texts(bytes in near_valid()) {
        check(&bytes)?;
    }
}

#[test]
fn unknown_keys_name_the_key_meant() {
    let base = SEEDS[0];
    for (key, meant) in [
        ("Ts", "dt"),
        ("sample_time", "dt"),
        ("B", "b"),
        ("noise_covariance", "noise_cov"),
    ] {
        let text = base.replacen("\"dt\"", &format!("\"{key}\""), 1);
        let text = if key == "B" {
            base.replacen("\"b\"", "\"B\"", 1)
        } else {
            text
        };
        let e = ModelFile::from_json(&text).unwrap_err().to_string();
        assert!(
            e.contains(&format!("unknown key `{key}`")) && e.contains(&format!("did you mean `{meant}`")),
            "{e}"
        );
    }
    let e = ModelFile::from_json(&base.replacen("\"dt\"", "\"zzzz\"", 1))
        .unwrap_err()
        .to_string();
    assert!(e.contains("known keys: a, b, c, d, dt"), "{e}");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, failure_persistence: None, rng_seed: proptest::test_runner::RngSeed::Fixed(5), ..ProptestConfig::default() })]

    /// Every finite double written to a model file reads back as the same double (docs/formats.md:
    /// "numbers round-trip exactly"); the default serde_json parser was 1 ulp off for some.
    #[test]
    fn every_finite_number_round_trips_exactly(v in prop::collection::vec(any::<f64>().prop_filter("finite", |x| x.is_finite()), 6)) {
        let text = format!(
            r#"{{"a": [[{:e}, {:e}], [{:e}, {:e}]], "b": [[{:e}], [{:e}]], "c": [[1.0, 0.0]], "d": [[0.0]], "dt": 0.02}}"#,
            v[0], v[1], v[2], v[3], v[4], v[5]
        );
        let m = ModelFile::from_json(&text).unwrap();
        let back = ModelFile::from_json(&m.to_json()).unwrap();
        let a = back.system.a();
        prop_assert_eq!(
            [a[(0, 0)], a[(0, 1)], a[(1, 0)], a[(1, 1)], back.system.b()[(0, 0)], back.system.b()[(1, 0)]],
            [v[0], v[1], v[2], v[3], v[4], v[5]]
        );
    }
}
