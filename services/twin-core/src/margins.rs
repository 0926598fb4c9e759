//! Live torque margins: the plant's margins with each bearer as the twin finds it.

use repoint_plant::condition::{
    Condition, FRICTION_FACTOR_RANGE, MOTOR_CONSTANT_FACTOR_RANGE, RESISTANCE_FACTOR_RANGE,
};
use repoint_plant::margins::{AsFound, Conditions, FoundSigma, ScenarioMargin};
use repoint_plant::{ParamError, Switch};

use crate::TwinStatus;

/// A twin's margins now, and what they rest on.
pub struct Live {
    pub at: Conditions,
    pub found: Vec<AsFound>,
    /// With their σ once the twin has estimates (each estimate's the filter's σ
    /// or the throw-to-throw scatter, the wider, and the definition's tolerances
    /// in what is not estimated); as designed (at `at`) before.
    pub scenarios: Vec<ScenarioMargin>,
    pub estimated: bool,
}

pub fn live(sw: &Switch, twin: &TwinStatus) -> Result<Live, ParamError> {
    let (at, found) = as_found(sw, twin);
    let estimated = twin.estimates_since_ns.is_some();
    let scenarios = if estimated {
        // The filter's σ, or the throw-to-throw scatter where that is wider.
        let sigma: Vec<FoundSigma> = (twin.bearers.iter())
            .map(|b| {
                let e = &b.estimates;
                let filter = FoundSigma {
                    friction_factor: e.friction_factor_sigma,
                    resistance_factor: e.resistance_factor_sigma,
                    motor_constant_factor: e.motor_constant_factor_sigma,
                    load_factor: e.load_factor_sigma,
                };
                b.estimate_scatter.map_or(filter, |s| filter.wider(s))
            })
            .collect();
        repoint_plant::margins::margins_with_uncertainty(sw, at, &found, &sigma)?
    } else {
        repoint_plant::margins::margins_as_found(sw, at, &[])?
    };
    Ok(Live {
        at,
        found,
        scenarios,
        estimated,
    })
}

/// Conditions and bearers as found: the lowest supply voltage last measured (the
/// design supply before any telemetry), each bearer's measured winding temperature
/// (ambient before any), and its friction, resistance and rail-load estimates.
fn as_found(sw: &Switch, twin: &TwinStatus) -> (Conditions, Vec<AsFound>) {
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
                friction_factor: clamp(b.estimates.friction_factor, FRICTION_FACTOR_RANGE),
                resistance_factor: clamp(b.estimates.resistance_factor, RESISTANCE_FACTOR_RANGE),
                motor_constant_factor: clamp(b.estimates.motor_constant_factor, MOTOR_CONSTANT_FACTOR_RANGE),
                ..Condition::default()
            },
            load_factor: b.estimates.load_factor.max(0.0),
            winding_temperature_c: b.motor_temperature_c.map_or(ambient, f64::from),
        })
        .collect();
    (at, found)
}

fn clamp(x: f64, (lo, hi): (f64, f64)) -> f64 {
    x.clamp(lo, hi)
}
