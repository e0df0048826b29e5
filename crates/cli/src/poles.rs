//! Parsing pole lists: comma-separated, a complex pole written `0.5+0.2i` or `0.5-0.2i`
//! (also `0.2i`, `-1e-3+2j`).

use washout_core::C64;

/// Parses one pole.
pub fn parse_pole(s: &str) -> Result<C64, String> {
    let t = s.trim();
    if t.is_empty() {
        return Err("empty pole".into());
    }
    let bad = || format!("cannot read the pole `{t}` (write e.g. 0.9, -2, 0.5+0.2i)");
    let Some(body) = t.strip_suffix(['i', 'j']) else {
        return t.parse::<f64>().map(|re| C64::new(re, 0.0)).map_err(|_| bad());
    };
    // Split at the last + or − that is not the leading sign nor part of an exponent.
    let bytes = body.as_bytes();
    let split = (1..bytes.len())
        .rev()
        .find(|&i| (bytes[i] == b'+' || bytes[i] == b'-') && !matches!(bytes[i - 1], b'e' | b'E'));
    let (re, im) = match split {
        Some(i) => (&body[..i], &body[i..]),
        None => ("0", body),
    };
    let im = match im {
        "" | "+" => "1",
        "-" => "-1",
        x => x,
    };
    let re: f64 = re.parse().map_err(|_| bad())?;
    let im: f64 = im.parse().map_err(|_| bad())?;
    Ok(C64::new(re, im))
}

/// Parses a comma-separated pole list.
pub fn parse_list(s: &str) -> Result<Vec<C64>, String> {
    let poles: Vec<C64> = s.split(',').map(parse_pole).collect::<Result<_, _>>()?;
    if let Some(p) = poles.iter().find(|p| !p.re.is_finite() || !p.im.is_finite()) {
        return Err(format!("pole {p} is not finite"));
    }
    Ok(poles)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_forms() {
        assert_eq!(parse_pole("-1").unwrap(), C64::new(-1.0, 0.0));
        assert_eq!(parse_pole("0.5+0.2i").unwrap(), C64::new(0.5, 0.2));
        assert_eq!(parse_pole("0.5-0.2i").unwrap(), C64::new(0.5, -0.2));
        assert_eq!(parse_pole("-1e-3+2j").unwrap(), C64::new(-1e-3, 2.0));
        assert_eq!(parse_pole("2e-1-1e-2i").unwrap(), C64::new(0.2, -0.01));
        assert_eq!(parse_pole("0.3i").unwrap(), C64::new(0.0, 0.3));
        assert_eq!(parse_pole("-i").unwrap(), C64::new(0.0, -1.0));
        assert!(parse_pole("0.5+x").is_err());
        assert!(parse_list("0.5,,0.2").is_err());
        assert_eq!(parse_list("-1,-2").unwrap().len(), 2);
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig { cases: 5000, failure_persistence: None, rng_seed: proptest::test_runner::RngSeed::Fixed(5), ..Default::default() })]

        /// Any text: a list of finite poles or a one-line error, never a panic.
        #[test]
        fn any_text_is_a_pole_list_or_one_line(s in "\\PC{0,40}") {
            match parse_list(&s) {
                Ok(ps) => proptest::prop_assert!(ps.iter().all(|p| p.re.is_finite() && p.im.is_finite())),
                Err(e) => proptest::prop_assert!(!e.is_empty() && !e.contains('\n')),
            }
        }

        /// Printed poles read back exactly (the `re±imi` form of the docs).
        #[test]
        fn printed_poles_read_back(re in -1e3f64..1e3, im in -1e3f64..1e3) {
            let text = format!("{re}{im:+}i");
            proptest::prop_assert_eq!(parse_pole(&text).unwrap(), C64::new(re, im));
        }
    }
}
