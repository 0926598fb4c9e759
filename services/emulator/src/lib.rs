//! Emulated Repoint switches: the plant model under its throw controller, seen
//! through realistic sensors, with faults from a scenario, publishing the
//! telemetry contract over Zenoh in real time, or offline as fast as possible;
//! and record (to MCAP) and replay of telemetry.

pub mod fleet;
pub mod record;
pub mod rng;
pub mod scenario;
pub mod sensors;
pub mod switch;
pub mod truth;

pub use fleet::{FleetConfig, RunStats, run_offline, run_online};
pub use scenario::Scenario;
pub use switch::EmulatedSwitch;

#[derive(Debug, thiserror::Error)]
pub enum EmulatorError {
    #[error("`{field}`: {reason}")]
    Config { field: String, reason: String },
    /// Names its field (`invalid `preset`: ...`); transparent, as its source
    /// would otherwise be printed twice in a chain.
    #[error(transparent)]
    Model(#[from] repoint_plant::ParamError),
    /// The emulated switch's plant left the model's validity: its telemetry
    /// would be no switch's, so the emulator stops rather than publish it.
    #[error("{site}/{switch}: the plant model left its validity: {failure}")]
    Plant {
        site: repoint_api::SiteId,
        switch: repoint_api::SwitchId,
        failure: repoint_plant::SimFailure,
    },
    #[error(transparent)]
    Scenario(#[from] scenario::ScenarioError),
    #[error(transparent)]
    Open(#[from] repoint_bus::BusError),
    #[error("zenoh: {0}")]
    Bus(String),
    #[error("{path}: {detail}")]
    Io { path: String, detail: String },
}
