//! The WebSocket protocol between the page and the server: JSON text messages, one object each,
//! tagged by `"type"`.
//!
//! Page → server ([`ClientMsg`], at most [`MAX_MESSAGE_BYTES`] bytes):
//! `{"type":"mouse","x":0.12}` (m, horizontal from the rail centre) · `{"type":"support","on":true}`
//! · `{"type":"record","on":true}` · `{"type":"redesign"}` · `{"type":"reset"}` ·
//! `{"type":"driver","value":"human"|"simulated"}` · `{"type":"actuator","value":"servo"|"force"}`
//! · `{"type":"alpha","value":0.2}` or `{"type":"alpha"}` (random, hidden).
//!
//! Server → page: `hello`, `samples` (rows of [`SAMPLE_FIELDS`]), `state`, `controller`,
//! `notice`, `stats`, `metrics`, `rejected`, `refused`.

use crate::redesign::ControllerInfo;
use crate::session::{ActuatorKind, Driver, Session};
use crate::timing::LoopStats;
use serde::Deserialize;
use serde_json::{json, Value};
use thiserror::Error;

/// Largest accepted page message (bytes); longer ones are rejected and counted.
pub const MAX_MESSAGE_BYTES: usize = 1024;

/// Fields of a row of a `samples` message, in order.
pub const SAMPLE_FIELDS: [&str; 9] = ["t", "phi", "v", "u", "x", "theta", "alpha", "gain", "flags"];

/// A message from the page.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "type", rename_all = "lowercase", deny_unknown_fields)]
pub enum ClientMsg {
    Mouse { x: f64 },
    Support { on: bool },
    Record { on: bool },
    Redesign {},
    Reset {},
    Driver { value: Driver },
    Actuator { value: ActuatorKind },
    Alpha { value: Option<f64> },
}

/// Why a page message was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    Oversized,
    Binary,
    Malformed,
    OutOfRange,
    /// Valid, but the session's command queue was full (a page sending faster than any
    /// person clicks): dropped.
    Overflow,
}

impl Rejection {
    /// Every kind, in the order of the counters of `/api/status`.
    pub const ALL: [Rejection; 5] = [
        Rejection::Oversized,
        Rejection::Binary,
        Rejection::Malformed,
        Rejection::OutOfRange,
        Rejection::Overflow,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Rejection::Oversized => "oversized",
            Rejection::Binary => "binary",
            Rejection::Malformed => "malformed",
            Rejection::OutOfRange => "out_of_range",
            Rejection::Overflow => "overflow",
        }
    }
}

/// Why a message could not be taken; the text is one line of at most a few hundred bytes.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ParseError {
    #[error("message of {0} bytes (limit {MAX_MESSAGE_BYTES})")]
    Oversized(usize),
    #[error("binary message of {0} bytes: the protocol is JSON text")]
    Binary(usize),
    #[error("malformed: {0}")]
    Malformed(String),
    #[error("{0}")]
    OutOfRange(String),
}

impl ParseError {
    pub fn kind(&self) -> Rejection {
        match self {
            ParseError::Oversized(_) => Rejection::Oversized,
            ParseError::Binary(_) => Rejection::Binary,
            ParseError::Malformed(_) => Rejection::Malformed,
            ParseError::OutOfRange(_) => Rejection::OutOfRange,
        }
    }
}

/// At most 200 characters of `s` on one line: the parser's messages can quote the input.
fn one_line(s: &str) -> String {
    washout_core::error::quoted(s, 200)
}

/// Parses and validates one text message.
pub fn parse(text: &str) -> Result<ClientMsg, ParseError> {
    if text.len() > MAX_MESSAGE_BYTES {
        return Err(ParseError::Oversized(text.len()));
    }
    let msg: ClientMsg = serde_json::from_str(text).map_err(|e| ParseError::Malformed(one_line(&e.to_string())))?;
    match msg {
        ClientMsg::Mouse { x } if !x.is_finite() || x.abs() > 10.0 => {
            Err(ParseError::OutOfRange(format!("mouse x = {x} is outside ±10 m")))
        }
        ClientMsg::Alpha { value: Some(a) } if !a.is_finite() || a.abs() > 0.5 => {
            Err(ParseError::OutOfRange(format!("incline {a} rad is outside ±0.5 rad")))
        }
        m => Ok(m),
    }
}

/// Parses the payload of a text frame as it came off the wire (UTF-8 is checked here).
pub fn parse_bytes(bytes: &[u8]) -> Result<ClientMsg, ParseError> {
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(ParseError::Oversized(bytes.len()));
    }
    match std::str::from_utf8(bytes) {
        Ok(text) => parse(text),
        Err(e) => Err(ParseError::Malformed(format!("not UTF-8 text: {e}"))),
    }
}

fn poles_json(p: &[washout_core::C64]) -> Value {
    Value::Array(p.iter().map(|z| json!([z.re, z.im])).collect())
}

/// `body` with its message type added.
pub fn tagged(kind: &str, mut body: Value) -> Value {
    if let Some(o) = body.as_object_mut() {
        o.insert("type".into(), kind.into());
    }
    body
}

/// The `controller` message: what the page shows of the active controller.
pub fn controller_json(c: Option<&ControllerInfo>) -> Value {
    tagged("controller", controller_body(c))
}

/// A controller's summary, as in the `controller` message and the metrics file.
pub fn controller_body(c: Option<&ControllerInfo>) -> Value {
    match c {
        None => json!({"id": 0}),
        Some(c) => json!({
            "id": c.id,
            "label": c.label,
            "actuator": c.actuator,
            "order": c.controller.nstates(),
            "poles": poles_json(&c.poles),
            "k1_residual": c.k1_residual,
            "slowest_distance": c.slowest_distance,
            "modulus_margin": c.modulus_margin,
            "peak_gain": c.peak_gain,
            "closed_loop_poles": poles_json(&c.closed_loop_poles),
            "model_poles": poles_json(&c.model_poles),
            "data_s": c.data_s,
            "notes": c.notes,
        }),
    }
}

/// The `state` message.
pub fn state_json(s: &Session) -> Value {
    json!({
        "type": "state",
        "t": s.time(),
        "trial": s.trial(),
        "driver": s.driver(),
        "actuator": s.actuator(),
        "support": s.support_requested(),
        "recording": s.recording(),
        "recorded_s": s.recorded_s(),
        "min_record_s": s.config().redesign.min_record_s,
        "redesign_running": s.redesign_running(),
        "fallen": s.fallen(),
        "waiting": s.waiting(),
        "alpha": s.alpha(),
        "alpha_hidden": s.alpha_hidden(),
        "controller": s.controller().map(|c| c.id).unwrap_or(0),
    })
}

/// The metrics file; the `metrics` message is this, [`tagged`].
pub fn metrics_body(s: &Session, id: &str, csv: &std::path::Path, rows: u64, stats: &LoopStats) -> Value {
    let controllers: Vec<Value> = s.controllers().iter().map(|c| controller_body(Some(c))).collect();
    json!({
        "session": id,
        "csv": csv.display().to_string(),
        "duration_s": s.time(),
        "rows": rows,
        "conditions": s.metrics().summary(),
        "segments": s.metrics().segment_summaries(),
        "controllers": controllers,
        "loop": stats.to_json(),
        "units": {
            "v": if s.actuator() == ActuatorKind::Servo { "m" } else { "N" },
            "theta": "rad"
        },
    })
}

/// A `notice` message.
pub fn notice_json(level: &str, text: &str) -> Value {
    json!({"type": "notice", "level": level, "text": text})
}

/// A document as file text: pretty JSON and a final newline.
pub fn file_text(v: &Value) -> String {
    serde_json::to_string_pretty(v).unwrap_or_default() + "\n"
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_parse_and_bad_ones_are_classified() {
        assert_eq!(parse(r#"{"type":"mouse","x":0.25}"#), Ok(ClientMsg::Mouse { x: 0.25 }));
        assert_eq!(parse(r#"{"type":"alpha"}"#), Ok(ClientMsg::Alpha { value: None }));
        assert_eq!(
            parse(r#"{"type":"driver","value":"simulated"}"#),
            Ok(ClientMsg::Driver {
                value: Driver::Simulated
            })
        );
        let kind = |s: &str| parse(s).unwrap_err().kind();
        assert_eq!(kind(r#"{"type":"mouse","x":1e308}"#), Rejection::OutOfRange);
        assert_eq!(kind(r#"{"type":"mouse"}"#), Rejection::Malformed);
        assert_eq!(kind(r#"{"type":"launch"}"#), Rejection::Malformed);
        assert_eq!(kind(r#"{"type":"reset","extra":1}"#), Rejection::Malformed);
        assert_eq!(kind("not json"), Rejection::Malformed);
        assert_eq!(kind(&" ".repeat(MAX_MESSAGE_BYTES + 1)), Rejection::Oversized);
        assert_eq!(kind(r#"{"type":"alpha","value":3.0}"#), Rejection::OutOfRange);
        // The parser quotes an unknown tag; the error stays on one line.
        let e = parse(r#"{"type":"a\nb"}"#).unwrap_err().to_string();
        assert!(!e.contains('\n') && e.contains("a\\nb"), "{e}");
        assert_eq!(parse_bytes(b"{\xff}").unwrap_err().kind(), Rejection::Malformed);
    }
}
