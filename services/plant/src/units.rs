//! Physical constants shared by the submodels (SI units).

/// Standard gravity, m/s².
pub const GRAVITY_M_S2: f64 = 9.806_65;

/// Temperature coefficient of resistance of annealed copper at 20 °C, 1/K
/// (IEC 60028: 0.00393).
pub const COPPER_ALPHA_PER_K: f64 = 0.003_93;

/// Reference temperature for resistances quoted on datasheets, °C.
pub const REFERENCE_TEMPERATURE_C: f64 = 20.0;
