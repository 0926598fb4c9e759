//! Events a switch publishes and commands it accepts (JSON only: a few a minute).

use serde::{Deserialize, Serialize};

use crate::codec::{check_version, from_json};
use crate::error::{ApiError, Reason};
use crate::health::CauseKind;
use crate::ids::{BearerNumber, SiteId, SwitchId};
use crate::keys::Key;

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

/// Which way a throw moves the rails.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ThrowDirection {
    /// Normal to reverse (cam angle rising).
    NormalToReverse,
    ReverseToNormal,
}

impl ThrowDirection {
    pub const ALL: [Self; 2] = [Self::NormalToReverse, Self::ReverseToNormal];

    /// The one moving to `to` (`Normal` or `Reverse`).
    pub fn towards(to: Position) -> Option<Self> {
        match to {
            Position::Reverse => Some(Self::NormalToReverse),
            Position::Normal => Some(Self::ReverseToNormal),
            Position::Moving | Position::Lost => None,
        }
    }

    /// The end it moves to.
    pub fn to(self) -> Position {
        match self {
            Self::NormalToReverse => Position::Reverse,
            Self::ReverseToNormal => Position::Normal,
        }
    }

    /// The other way.
    pub fn opposite(self) -> Self {
        match self {
            Self::NormalToReverse => Self::ReverseToNormal,
            Self::ReverseToNormal => Self::NormalToReverse,
        }
    }

    /// Its place in a table per direction.
    pub fn index(self) -> usize {
        self as usize
    }

    /// As stored and sent: `normal_to_reverse`, `reverse_to_normal`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::NormalToReverse => "normal_to_reverse",
            Self::ReverseToNormal => "reverse_to_normal",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|d| d.as_str() == name)
    }

    /// In words, for messages: "normal to reverse".
    pub fn words(self) -> &'static str {
        match self {
            Self::NormalToReverse => "normal to reverse",
            Self::ReverseToNormal => "reverse to normal",
        }
    }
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
    DriveFault { bearer: BearerNumber, tripped: bool },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EventMessage {
    pub version: u16,
    pub site: SiteId,
    pub switch: SwitchId,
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
    /// On receipt: refused as `future_time` if stamped more than `MAX_AHEAD_NS`
    /// after `now_ns` (the receiver's UTC clock), as telemetry is.
    pub fn check_received(&self, now_ns: i64) -> Result<(), ApiError> {
        if self.t_ns > now_ns.saturating_add(crate::telemetry::MAX_AHEAD_NS) {
            return Err(ApiError::new(
                Reason::FutureTime,
                "t_ns",
                format!(
                    "{} is {:.1} s ahead of the receiver's clock",
                    self.t_ns,
                    self.t_ns.saturating_sub(now_ns) as f64 * 1e-9
                ),
            ));
        }
        Ok(())
    }

    /// Decode and validate an event; `key` (the Zenoh key it arrived on) must agree.
    pub fn decode(payload: &[u8], key: Option<&str>) -> Result<Self, ApiError> {
        let key = key.map(Key::parse).transpose()?;
        if payload.len() > MAX_EVENT_BYTES {
            return Err(ApiError::new(
                Reason::Oversize,
                "payload",
                format!("{} bytes, at most {MAX_EVENT_BYTES}", payload.len()),
            ));
        }
        let m: EventMessage = from_json(payload)?;
        check_version(m.version)?;
        if m.t_ns <= 0 {
            return Err(ApiError::new(Reason::OutOfRange, "t_ns", "must be after 1970"));
        }
        if let Some(k) = key
            && !matches!(&k, Key::Events { site, switch } if *site == m.site && *switch == m.switch)
        {
            return Err(ApiError::new(
                Reason::MalformedKey,
                "key",
                format!("an event of {}/{} does not belong on {k:?}", m.site, m.switch),
            ));
        }
        match &m.event {
            Event::ThrowCommanded {
                request_id: Some(id), ..
            } if id.len() > 128 => Err(ApiError::new(Reason::Oversize, "event.request_id", "at most 128 bytes")),
            _ => Ok(m),
        }
    }
}

/// Largest event payload accepted, bytes (an event is well under 1 KiB).
pub const MAX_EVENT_BYTES: usize = 4096;

/// Where an alarm is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AlarmState {
    Raised,
    /// Its severity or evidence changed.
    Updated,
    Acknowledged,
    Cleared,
}

/// How bad an alarm's cause is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AlarmSeverity {
    Degraded,
    Fault,
}

impl AlarmSeverity {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Degraded => "degraded",
            Self::Fault => "fault",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "degraded" => Some(Self::Degraded),
            "fault" => Some(Self::Fault),
            _ => None,
        }
    }
}

impl std::fmt::Display for AlarmSeverity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// An alarm as the twin service holds it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Alarm {
    pub id: i64,
    pub cause: CauseKind,
    /// Bearer from 1, or none for the whole switch.
    pub bearer: Option<BearerNumber>,
    pub severity: AlarmSeverity,
    pub message: String,
    pub state: AlarmState,
    pub raised_ns: i64,
    pub acknowledged_ns: Option<i64>,
    pub cleared_ns: Option<i64>,
}

/// An alarm change, published by the twin service on `.../alarms` (JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AlarmMessage {
    pub version: u16,
    pub site: SiteId,
    pub switch: SwitchId,
    /// When the change happened, UTC ns.
    pub t_ns: i64,
    pub alarm: Alarm,
}

impl AlarmMessage {
    pub fn decode(payload: &[u8]) -> Result<Self, ApiError> {
        let m: AlarmMessage = from_json(payload)?;
        check_version(m.version)?;
        Ok(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_throw_direction_is_one_name_in_json_and_in_storage_and_knows_its_end() {
        for d in ThrowDirection::ALL {
            assert_eq!(serde_json::to_string(&d).ok(), Some(format!("\"{}\"", d.as_str())));
            assert_eq!(ThrowDirection::from_name(d.as_str()), Some(d));
            assert_eq!(ThrowDirection::towards(d.to()), Some(d));
            assert_ne!(d.opposite(), d);
            assert_eq!(d.opposite().opposite(), d);
            assert_eq!(d.words(), d.as_str().replace('_', " "));
        }
        assert_ne!(ThrowDirection::ALL[0].index(), ThrowDirection::ALL[1].index());
        assert_eq!(ThrowDirection::from_name("to_reverse"), None);
        assert_eq!(ThrowDirection::towards(Position::Moving), None);
    }

    #[test]
    fn an_alarm_severity_is_one_name_in_json_in_storage_and_in_text() {
        for s in [AlarmSeverity::Degraded, AlarmSeverity::Fault] {
            let json = serde_json::to_string(&s).ok();
            assert_eq!(json, Some(format!("\"{}\"", s.as_str())));
            assert_eq!(AlarmSeverity::from_name(s.as_str()), Some(s));
            assert_eq!(s.to_string(), s.as_str());
        }
        assert_eq!(AlarmSeverity::from_name("critical"), None);
        // An alarm message with another severity is refused whole.
        let bad = br#"{"version":1,"site":"s","switch":"w","t_ns":0,"alarm":{"id":1,"cause":"friction_rise","bearer":2,"severity":"critical","message":"m","state":"raised","raised_ns":0,"acknowledged_ns":null,"cleared_ns":null}}"#;
        assert!(AlarmMessage::decode(bad).is_err());
        let good = String::from_utf8_lossy(bad).replace("critical", "fault");
        assert_eq!(
            AlarmMessage::decode(good.as_bytes()).map(|m| m.alarm.severity).ok(),
            Some(AlarmSeverity::Fault)
        );
        // And one with a cause this contract does not name, naming the field.
        let unknown = good.replace("friction_rise", "wear");
        let e = AlarmMessage::decode(unknown.as_bytes()).err().map(|e| e.to_string());
        assert!(e.as_deref().is_some_and(|e| e.contains("alarm.cause")), "{e:?}");
        assert_eq!(
            AlarmMessage::decode(good.as_bytes()).map(|m| m.alarm.cause).ok(),
            Some(CauseKind::FrictionRise)
        );
    }
}
