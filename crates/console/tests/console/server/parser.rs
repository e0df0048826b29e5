//! The page-message parser under random input: random bytes, and near-valid messages mutated
//! from valid ones (bytes flipped, inserted, deleted, duplicated, JSON tokens spliced in). It
//! never panics; what it accepts is in range; what it refuses gets one short line and the
//! right kind.

use crate::SERIAL;
use proptest::prelude::*;
use washout_console::protocol::{parse, parse_bytes, ClientMsg, Rejection, MAX_MESSAGE_BYTES};

/// One message of every kind.
const VALID: &[&str] = &[
    r#"{"type":"mouse","x":0.12}"#,
    r#"{"type":"mouse","x":-3.5e-2}"#,
    r#"{"type":"support","on":true}"#,
    r#"{"type":"record","on":false}"#,
    r#"{"type":"redesign"}"#,
    r#"{"type":"reset"}"#,
    r#"{"type":"driver","value":"human"}"#,
    r#"{"type":"driver","value":"simulated"}"#,
    r#"{"type":"actuator","value":"servo"}"#,
    r#"{"type":"actuator","value":"force"}"#,
    r#"{"type":"alpha","value":0.2}"#,
    r#"{"type":"alpha"}"#,
    r#"{"type":"alpha","value":null}"#,
];

/// Tokens a near-miss is made of.
const TOKENS: &[&str] = &[
    "1e400",
    "-1e400",
    "1e-400",
    "NaN",
    "Infinity",
    "-0",
    "0.5000001",
    "10.000001",
    "99999999999999999999999",
    "null",
    "true",
    "false",
    "\"\"",
    "\"\\u0000\"",
    "\"\\ud800\"",
    "\"\\n\"",
    "\"a\\nb\"",
    "\"\\\"\"",
    "{",
    "}",
    "[",
    "]",
    ",",
    ":",
    "\"type\"",
    "\"mouse\"",
    "\"x\"",
    "\"value\"",
    "\"on\"",
    "\u{feff}",
    "\u{0}",
    "\n",
    "\\",
    "\"",
    "\u{2028}",
    "é",
    "\u{10ffff}",
];

#[derive(Debug, Clone)]
enum Edit {
    Flip(usize, u8),
    Insert(usize, u8),
    Delete(usize, usize),
    Splice(usize, usize),
    Duplicate(usize, usize),
    Nest(usize),
    Pad(usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        (any::<usize>(), 0u8..8).prop_map(|(i, b)| Edit::Flip(i, b)),
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Edit::Insert(i, b)),
        (any::<usize>(), 1usize..6).prop_map(|(i, n)| Edit::Delete(i, n)),
        (any::<usize>(), 0..TOKENS.len()).prop_map(|(i, t)| Edit::Splice(i, t)),
        (any::<usize>(), 1usize..40).prop_map(|(i, n)| Edit::Duplicate(i, n)),
        (1usize..400).prop_map(Edit::Nest),
        (0usize..1200).prop_map(Edit::Pad),
    ]
}

fn apply(m: &mut Vec<u8>, e: &Edit) {
    let at = |i: usize, m: &Vec<u8>| if m.is_empty() { 0 } else { i % (m.len() + 1) };
    match *e {
        Edit::Flip(i, b) if !m.is_empty() => {
            let i = i % m.len();
            m[i] ^= 1 << b;
        }
        Edit::Flip(..) => {}
        Edit::Insert(i, b) => {
            let i = at(i, m);
            m.insert(i, b);
        }
        Edit::Delete(i, n) => {
            let i = at(i, m);
            let j = (i + n).min(m.len());
            m.drain(i..j);
        }
        Edit::Splice(i, t) => {
            let i = at(i, m);
            m.splice(i..i, TOKENS[t].bytes());
        }
        Edit::Duplicate(i, n) => {
            let i = at(i, m);
            let j = (i + n).min(m.len());
            let piece: Vec<u8> = m[i..j].to_vec();
            m.splice(j..j, piece);
        }
        Edit::Nest(depth) => {
            let mut v = "[".repeat(depth).into_bytes();
            v.extend_from_slice(m);
            v.extend(std::iter::repeat_n(b']', depth));
            *m = v;
        }
        Edit::Pad(n) => m.extend(std::iter::repeat_n(b' ', n)),
    }
}

/// The parser's contract on any input. (Each case holds [`SERIAL`]: the parser is CPU-bound and
/// the timing tests must not share the machine with it.)
fn contract(bytes: &[u8]) -> Result<(), TestCaseError> {
    let _serial = SERIAL.blocking_lock();
    let got = parse_bytes(bytes);
    if let Ok(text) = std::str::from_utf8(bytes) {
        prop_assert_eq!(&parse(text), &got, "parse and parse_bytes agree");
    }
    match got {
        Ok(ClientMsg::Mouse { x }) => prop_assert!(x.is_finite() && x.abs() <= 10.0, "mouse {}", x),
        Ok(ClientMsg::Alpha { value: Some(a) }) => prop_assert!(a.is_finite() && a.abs() <= 0.5, "alpha {}", a),
        Ok(_) => {}
        Err(e) => {
            let line = e.to_string();
            prop_assert!(!line.is_empty() && line.len() <= 400, "{:?}", line);
            prop_assert!(!line.chars().any(char::is_control), "one line: {:?}", line);
            prop_assert_eq!(
                e.kind() == Rejection::Oversized,
                bytes.len() > MAX_MESSAGE_BYTES,
                "{}",
                line
            );
            prop_assert!(e.kind() != Rejection::Binary && e.kind() != Rejection::Overflow);
        }
    }
    Ok(())
}

#[test]
fn every_valid_message_parses() {
    for m in VALID {
        assert!(parse(m).is_ok(), "{m}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 4000, failure_persistence: None, rng_seed: proptest::test_runner::RngSeed::Fixed(40), ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_are_refused_in_one_line(bytes in prop::collection::vec(any::<u8>(), 0..1300)) {
        contract(&bytes)?;
    }

    #[test]
    fn random_text_is_refused_in_one_line(text in "\\PC{0,200}") {
        contract(text.as_bytes())?;
    }

    #[test]
    fn near_valid_messages_parse_in_range_or_are_refused_in_one_line(
        base in 0..VALID.len(),
        edits in prop::collection::vec(edit(), 1..6),
    ) {
        let mut m = VALID[base].as_bytes().to_vec();
        for e in &edits {
            apply(&mut m, e);
        }
        contract(&m)?;
    }
}
