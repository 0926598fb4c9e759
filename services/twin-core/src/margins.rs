//! Live torque margins: the plant's margins with each bearer as the twin finds it.

use repoint_plant::Switch;
use repoint_plant::condition::Condition;
use repoint_plant::margins::{AsFound, Conditions};

use crate::TwinStatus;

/// Conditions and bearers as found: the lowest supply voltage last measured (the
/// design supply before any telemetry), each bearer's measured winding temperature
/// (ambient before any), and its friction, resistance and rail-load estimates.
pub fn as_found(sw: &Switch, twin: &TwinStatus) -> (Conditions, Vec<AsFound>) {
    let supply = twin
        .bearers
        .iter()
        .filter_map(|b| b.supply_voltage_v)
        .map(f64::from)
        .fold(f64::INFINITY, f64::min);
    let ambient = sw.params.ambient_temperature_c;
    let at = Conditions {
        supply_voltage_v: if supply.is_finite() {
            supply
        } else {
            sw.params.drive.supply_voltage_v
        },
        winding_temperature_c: ambient,
    };
    let found = twin
        .bearers
        .iter()
        .map(|b| AsFound {
            condition: Condition {
                friction_factor: b.estimates.friction_factor.clamp(0.1, 100.0),
                resistance_factor: b.estimates.resistance_factor.clamp(0.5, 10.0),
                motor_constant_factor: b.estimates.motor_constant_factor.clamp(0.5, 2.0),
                ..Condition::default()
            },
            load_factor: b.estimates.load_factor.max(0.0),
            winding_temperature_c: b.motor_temperature_c.map_or(ambient, f64::from),
        })
        .collect();
    (at, found)
}
