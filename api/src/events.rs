//! Events a switch publishes and commands it accepts (JSON only: a few a minute).

use serde::{Deserialize, Serialize};

use crate::codec::{check_version, from_json};
use crate::error::{ApiError, Reason};

/// Where the switch rails are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Position {
    Normal,
    Reverse,
    /// Between the ends.
    Moving,
    /// Detection lost (bearers disagree, or a sensor failed).
    Lost,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Event {
    /// A throw began.
    ThrowCommanded {
        to: Position,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        request_id: Option<String>,
    },
    /// Detection changed: where the rails are and whether they are locked there.
    Detection { position: Position, locked: bool },
    /// A bearer's drive tripped or recovered.
    DriveFault { bearer: u8, tripped: bool },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EventMessage {
    pub version: u16,
    pub site: String,
    pub switch: String,
    /// UTC, ns since the Unix epoch.
    pub t_ns: i64,
    pub event: Event,
}

/// A request to throw, published on `.../command`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandMessage {
    pub version: u16,
    /// Echoed in the `throw_commanded` event it causes.
    pub request_id: String,
    /// `normal` or `reverse`.
    pub throw_to: Position,
}

impl CommandMessage {
    pub fn decode(payload: &[u8]) -> Result<Self, ApiError> {
        let c: CommandMessage = from_json(payload)?;
        check_version(c.version)?;
        if !matches!(c.throw_to, Position::Normal | Position::Reverse) {
            return Err(ApiError::new(
                Reason::OutOfRange,
                "throw_to",
                "must be `normal` or `reverse`",
            ));
        }
        if c.request_id.len() > 128 {
            return Err(ApiError::new(Reason::Oversize, "request_id", "at most 128 bytes"));
        }
        Ok(c)
    }
}

impl EventMessage {
    pub fn decode(payload: &[u8]) -> Result<Self, ApiError> {
        let m: EventMessage = from_json(payload)?;
        check_version(m.version)?;
        Ok(m)
    }
}
