//! What a twin shows a viewer: frames of its state, decimated to a viewing rate,
//! and its events, handed to a sink that must never block ingest. The twin knows
//! nothing of Rerun; `repoint-view` implements the sink.

use repoint_api::BearerNumber;
use repoint_api::{SiteId, SwitchId};

use repoint_api::Sample;
use repoint_estimator::{Estimates, Status};
use serde::{Deserialize, Serialize};

/// Where to stream twins' state (off unless `save` or `connect` is given).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ViewConfig {
    /// Write the recording to this `.rrd` file.
    pub save: Option<std::path::PathBuf>,
    /// Stream to a viewer, e.g. `rerun+http://127.0.0.1:9876/proxy`.
    pub connect: Option<String>,
    /// Frames per second per twin, whatever the telemetry rate (at most its
    /// share of `max_total_hz`).
    pub rate_hz: f64,
    /// Frames per second over all twins: with many twins each gets
    /// `max_total_hz / twins`. Logging a frame (some 30 entities) costs the sink
    /// about 1.5 ms of a core (measured: ~600 frames/s saturate one), so 100 keeps
    /// it to a sixth of a core, whatever the fleet, and leaves ingest its cores.
    pub max_total_hz: f64,
    /// Frames and events the sink queue holds before new ones are dropped (and counted).
    pub queue: usize,
    /// Points along each rail's deflected shape.
    pub rail_points: usize,
    /// The 3D scene draws the rails' and hoppers' displacements this many times
    /// their size (a 0.16 m throw on a 1.435 m gauge is hard to see at 1).
    pub exaggeration: f64,
    /// The switch (`site/switch`) whose tab the viewer shows first; the fleet's if none.
    pub focus: Option<String>,
}

impl Default for ViewConfig {
    fn default() -> Self {
        Self {
            save: None,
            connect: None,
            rate_hz: 50.0,
            max_total_hz: 100.0,
            queue: 4096,
            rail_points: 41,
            exaggeration: 3.0,
            focus: None,
        }
    }
}

impl ViewConfig {
    pub fn enabled(&self) -> bool {
        self.save.is_some() || self.connect.is_some()
    }
}

/// One bearer at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct BearerFrame {
    pub bearer: BearerNumber,
    /// Position along the switch from the heel, m.
    pub x_m: f64,
    pub working: bool,
    pub status: Status,
    /// The last measured sample, if any.
    pub measured: Option<Sample>,
    pub model_current_a: f64,
    pub model_motor_speed_rad_s: f64,
    pub model_cam_angle_rad: f64,
    pub model_cam_torque_nm: f64,
    /// Where the model's hopper is: towards reverse and up, m.
    pub hopper_lateral_m: f64,
    pub hopper_vertical_m: f64,
    pub estimates: Estimates,
}

/// A twin at one instant: its bearers and its rails' deflected shape.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub site: SiteId,
    pub switch: SwitchId,
    pub t_ns: i64,
    pub status: Status,
    pub bearers: Vec<BearerFrame>,
    /// The switch rails' shape: at `rail_x_m` from the heel, vertical (up) and
    /// lateral (towards reverse) displacement from the normal position, m.
    pub rail_x_m: Vec<f64>,
    pub rail_vertical_m: Vec<f64>,
    pub rail_lateral_m: Vec<f64>,
    /// The lateral displacement of the fully reversed rail at the same points, m.
    pub reverse_lateral_m: Vec<f64>,
    pub gauge_m: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub enum ViewEvent {
    /// A line for the switch's log: a throw, a health change, an alarm.
    Log {
        site: SiteId,
        switch: SwitchId,
        t_ns: i64,
        level: &'static str,
        text: String,
    },
    /// Minimum torque margin per scenario (name, N·m), after each judged throw.
    Margins {
        site: SiteId,
        switch: SwitchId,
        t_ns: i64,
        scenarios: Vec<ScenarioMargin>,
    },
}

/// The least margin of any working bearer over the stroke, in one failure scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioMargin {
    /// `all`, `without bearer N`, `only bearer N`.
    pub name: String,
    pub bearers_working: usize,
    pub min_margin_nm: f64,
    /// With the working cams locked reverse, the rail's toe's gap to its route, m:
    /// the route counts as set within `repoint_plant::switch::TOE_GAP_TOLERANCE_M`.
    pub toe_gap_m: f64,
}

/// Takes frames and events without ever blocking: a full sink drops and counts.
pub trait ViewSink: Send + Sync {
    /// Whether a frame of this twin at `t_ns` would be shown (asked before one is
    /// built, so frames over the sink's budget cost nothing).
    fn wants_frame(&self, site: &SiteId, switch: &SwitchId, t_ns: i64) -> bool;
    fn frame(&self, frame: Frame);
    fn event(&self, event: ViewEvent);
    /// Frames and events dropped so far.
    fn dropped(&self) -> u64;
}
