//! The switch as its twin found it against its definition: each calibrated value
//! with its uncertainty, the definition's value and the throws it came from.

use repoint_api::BearerNumber;
use repoint_estimator::{Calibrated, Quantity};
use repoint_plant::Switch;
use serde::Serialize;

#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct CalibrationValue {
    #[schema(value_type = u8)]
    pub bearer: BearerNumber,
    #[schema(value_type = String)]
    pub quantity: Quantity,
    pub unit: &'static str,
    pub definition: f64,
    pub calibrated: f64,
    /// 1 σ, in the value's unit; none where the twin has no measure of it.
    pub sigma: Option<f64>,
    /// Healthy throws it rests on.
    pub throws: u32,
    /// For friction's temperature law: the gearhead temperatures of those throws, °C.
    pub temperature_range_c: Option<[f64; 2]>,
}

/// The calibrated values in the definition's units.
pub fn values(definition_switch: &Switch, learnt: &[Calibrated]) -> Vec<CalibrationValue> {
    learnt
        .iter()
        .filter_map(|c| {
            let b = definition_switch.bearers.get(c.bearer.index())?;
            let (definition, scale) = match c.quantity {
                Quantity::Resistance20c => (b.motor.resistance_ohm_20c, b.motor.resistance_ohm_20c),
                Quantity::BackEmfConstant => (b.motor.back_emf_v_s_per_rad, b.motor.back_emf_v_s_per_rad),
                Quantity::TorqueConstant => (b.motor.torque_constant_nm_per_a, b.motor.torque_constant_nm_per_a),
                Quantity::FrictionFactor20c | Quantity::RailLoadFactor => (1.0, 1.0),
                Quantity::FrictionTemperatureCoeff => (b.gearhead.friction_temperature_coeff_per_k, 1.0),
                Quantity::CurrentOffset => (0.0, 1.0),
            };
            // The current sensor's gain error enters R, the friction and the
            // rail-load factor unseen (uniform ±tolerance: σ = tolerance / √3).
            let gain = match c.quantity {
                Quantity::Resistance20c | Quantity::RailLoadFactor | Quantity::FrictionFactor20c => {
                    definition_switch.params.drive.current_sensor_gain_tolerance / 3f64.sqrt()
                }
                _ => 0.0,
            };
            let calibrated = c.value * scale;
            Some(CalibrationValue {
                bearer: c.bearer,
                quantity: c.quantity,
                unit: c.quantity.unit(),
                definition,
                calibrated,
                sigma: c
                    .sigma
                    .is_finite()
                    .then(|| (c.sigma * scale).hypot(gain * calibrated.abs())),
                throws: c.throws,
                temperature_range_c: c.temperature_range_c,
            })
        })
        .collect()
}
