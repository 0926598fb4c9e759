//! The repoint-twin telemetry contract: key expressions, messages, their two
//! encodings and their validation. Documented for implementers in `api/README.md`;
//! this crate is the reference implementation of that document.
//!
//! No I/O: publishers and subscribers (the emulator, the twin service, a
//! vendor's controller) bring their own transport.

pub mod codec;
pub mod error;
pub mod events;
pub mod fleet;
pub mod health;
pub mod ids;
pub mod keys;
pub mod telemetry;

pub use codec::{BINARY_ENCODING, Encoding, JSON_ENCODING, decode_telemetry, encode_telemetry};
pub use error::{ApiError, Reason};
pub use events::{
    Alarm, AlarmMessage, AlarmSeverity, AlarmState, CommandMessage, Event, EventMessage, Position, ThrowDirection,
};
pub use fleet::{InstanceInfo, Rank};
pub use health::{CauseKind, HealthStatus};
pub use ids::{BearerNumber, InstanceId, SiteId, SwitchId, SwitchRef};
pub use keys::Key;
pub use telemetry::{DriveStatus, Sample, TelemetryBatch};

/// The contract version this crate speaks.
pub const VERSION: u16 = 1;
