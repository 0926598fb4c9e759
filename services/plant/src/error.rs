//! Parameter validation: one error type, one set of checks, used by every submodel.

use std::fmt;

/// A parameter that failed validation, with the dotted path of the field
/// (e.g. `bearers[2].motor.inductance_h`) and why it was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct ParamError {
    pub field: String,
    pub reason: String,
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "invalid `{}`: {}", self.field, self.reason)
    }
}

impl ParamError {
    pub fn new(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// Prefix the field path, so nested validators report the full path.
    pub fn within(mut self, prefix: &str) -> Self {
        self.field = format!("{prefix}.{}", self.field);
        self
    }
}

/// Strictly positive and finite.
pub fn positive(field: &str, value: f64) -> Result<(), ParamError> {
    if !value.is_finite() {
        return Err(ParamError::new(field, format!("must be finite, got {value}")));
    }
    if value <= 0.0 {
        return Err(ParamError::new(field, format!("must be > 0, got {value}")));
    }
    Ok(())
}

/// Zero or positive and finite.
pub fn non_negative(field: &str, value: f64) -> Result<(), ParamError> {
    if !value.is_finite() {
        return Err(ParamError::new(field, format!("must be finite, got {value}")));
    }
    if value < 0.0 {
        return Err(ParamError::new(field, format!("must be >= 0, got {value}")));
    }
    Ok(())
}

/// Finite and inside `[lo, hi]`.
pub fn in_range(field: &str, value: f64, lo: f64, hi: f64) -> Result<(), ParamError> {
    if !value.is_finite() || value < lo || value > hi {
        return Err(ParamError::new(
            field,
            format!("must be in [{lo}, {hi}], got {}", shown(value)),
        ));
    }
    Ok(())
}

/// The unit a parameter is given in, for the hint when a value is implausible: a
/// value outside its range that lands inside it after the usual slip of units
/// (mm typed as m, g as kg, degrees as radians, % as a fraction) is most likely
/// that slip.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unit {
    Metre,
    Kilogram,
    Ohm,
    Henry,
    Radian,
    Second,
    /// A dimensionless fraction (an efficiency).
    Fraction,
    Celsius,
    Pascal,
    Volt,
    Ampere,
    /// A temperature coefficient, 1/K (typed as %/K).
    PerKelvin,
    /// A moment of inertia, kg·m² (typed in kg·cm² or g·cm², as datasheets give it).
    KilogramSquareMetre,
    /// A torque constant, N·m/A (typed in N·cm/A or mN·m/A).
    NewtonMetrePerAmpere,
    /// A back-emf constant, V·s/rad (typed in V/krpm, as datasheets give it).
    VoltSecondPerRadian,
    /// A reduction ratio, input over output (typed the other way up).
    Ratio,
    /// No usual slip to suggest.
    Other,
}

/// How a value typed in another unit maps to this one.
#[derive(Debug, Clone, Copy)]
enum Slip {
    Scale(f64),
    Offset(f64),
    Invert,
}

impl Slip {
    fn apply(self, v: f64) -> f64 {
        match self {
            Slip::Scale(f) => v * f,
            Slip::Offset(o) => v + o,
            Slip::Invert => 1.0 / v,
        }
    }
}

/// 1 V/krpm in V·s/rad: 1 V at 1000 rev/min.
const V_PER_KRPM: f64 = 60.0 / (2.0 * std::f64::consts::PI * 1000.0);

impl Unit {
    /// `(slip, what the value would then have been typed in)`, likeliest first.
    fn slips(self) -> &'static [(Slip, &'static str)] {
        match self {
            Unit::Metre => &[(Slip::Scale(1e-3), "millimetres"), (Slip::Scale(1e-2), "centimetres")],
            Unit::Kilogram => &[(Slip::Scale(1e-3), "grams"), (Slip::Scale(1e3), "tonnes")],
            Unit::Ohm => &[(Slip::Scale(1e-3), "milliohms")],
            Unit::Henry => &[(Slip::Scale(1e-3), "millihenries"), (Slip::Scale(1e-6), "microhenries")],
            Unit::Radian => &[(Slip::Scale(std::f64::consts::PI / 180.0), "degrees")],
            Unit::Second => &[(Slip::Scale(1e-3), "milliseconds")],
            Unit::Fraction => &[(Slip::Scale(1e-2), "percent")],
            Unit::Celsius => &[(Slip::Offset(-273.15), "kelvin")],
            Unit::Pascal => &[
                (Slip::Scale(1e9), "gigapascals"),
                (Slip::Scale(1e6), "megapascals"),
                (Slip::Scale(1e3), "kilopascals"),
            ],
            Unit::Volt => &[(Slip::Scale(1e-3), "millivolts"), (Slip::Scale(1e3), "kilovolts")],
            Unit::Ampere => &[(Slip::Scale(1e-3), "milliamperes")],
            Unit::PerKelvin => &[(Slip::Scale(1e-2), "percent per kelvin")],
            Unit::KilogramSquareMetre => &[(Slip::Scale(1e-4), "kg·cm²"), (Slip::Scale(1e-7), "g·cm²")],
            Unit::NewtonMetrePerAmpere => &[(Slip::Scale(1e-2), "N·cm/A"), (Slip::Scale(1e-3), "mN·m/A")],
            Unit::VoltSecondPerRadian => &[(Slip::Scale(V_PER_KRPM), "V/krpm")],
            Unit::Ratio => &[(Slip::Invert, "the ratio the other way up (output over input)")],
            Unit::Other => &[],
        }
    }

    /// The symbol as it follows a number (" m"), or nothing.
    fn suffix(self) -> String {
        match self.symbol() {
            "" => String::new(),
            sym => format!(" {sym}"),
        }
    }

    fn symbol(self) -> &'static str {
        match self {
            Unit::Metre => "m",
            Unit::Kilogram => "kg",
            Unit::Ohm => "Ω",
            Unit::Henry => "H",
            Unit::Radian => "rad",
            Unit::Second => "s",
            Unit::Celsius => "°C",
            Unit::Pascal => "Pa",
            Unit::Volt => "V",
            Unit::Ampere => "A",
            Unit::PerKelvin => "1/K",
            Unit::KilogramSquareMetre => "kg·m²",
            Unit::NewtonMetrePerAmpere => "N·m/A",
            Unit::VoltSecondPerRadian => "V·s/rad",
            Unit::Fraction | Unit::Ratio | Unit::Other => "",
        }
    }
}

/// Finite and inside the plausible range `[lo, hi]` for a Repoint switch; a value
/// outside it is refused with the range and, where slips of units explain it,
/// each value it may have meant ("did you mean 0.16 m? 160 looks like
/// millimetres"; "did you mean 0.016 m or 0.16 m? 16 looks like millimetres or
/// centimetres").
pub fn plausible(field: &str, value: f64, lo: f64, hi: f64, unit: Unit) -> Result<(), ParamError> {
    if value.is_finite() && (lo..=hi).contains(&value) {
        return Ok(());
    }
    let unit_suffix = unit.suffix();
    let reason = format!("must be in [{lo}, {hi}]{unit_suffix}, got {}", shown(value));
    Err(ParamError::new(field, reason + &slip_hint(value, lo, hi, unit)))
}

/// Where slips of units bring `value` into `[lo, hi]`, the hint naming each
/// value it may have meant ("; did you mean 0.16 m? 160 looks like
/// millimetres"); else empty.
pub fn slip_hint(value: f64, lo: f64, hi: f64, unit: Unit) -> String {
    let unit_suffix = unit.suffix();
    let meant: Vec<(f64, &str)> = unit
        .slips()
        .iter()
        .map(|&(slip, typed)| (tidy(slip.apply(value)), typed))
        .filter(|(v, _)| value.is_finite() && (lo..=hi).contains(v))
        .collect();
    if meant.is_empty() {
        return String::new();
    }
    let values: Vec<String> = meant.iter().map(|&(v, _)| format!("{v}{unit_suffix}")).collect();
    let typed: Vec<&str> = meant.iter().map(|&(_, t)| t).collect();
    format!(
        "; did you mean {}? {} looks like {}",
        values.join(" or "),
        shown(value),
        typed.join(" or ")
    )
}

/// A value as typed, but in exponent form where plain digits would run long (1e308
/// is not 309 digits).
fn shown(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && a.is_finite() && !(1e-6..1e9).contains(&a) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// Twelve significant figures: a value meant, without the float noise of the
/// conversion (293 K is 19.85 °C, not 19.850000000000023).
fn tidy(v: f64) -> f64 {
    round_to_figures(v, 12)
}

/// `v` rounded to `figures` significant figures (zero and non-finite values as
/// they are; never -0).
pub fn round_to_figures(v: f64, figures: i32) -> f64 {
    if v == 0.0 || !v.is_finite() {
        return v;
    }
    let scale = 10f64.powi(figures - 1 - v.abs().log10().floor() as i32);
    (v * scale).round() / scale + 0.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_implausible_value_names_the_range_and_the_slip() {
        let e = plausible("tip_throw_m", 160.0, 0.01, 0.5, Unit::Metre).expect_err("160 m");
        assert_eq!(e.field, "tip_throw_m");
        assert!(e.reason.contains("[0.01, 0.5] m"), "{e}");
        assert!(
            e.reason.contains("did you mean 0.16 m? 160 looks like millimetres"),
            "{e}"
        );
        let e = plausible("lock_tolerance_rad", 1.0, 1e-4, 0.2, Unit::Radian).expect_err("1 rad");
        assert!(e.reason.contains("looks like degrees"), "{e}");
        let e = plausible("resistance_ohm_20c", 1e300, 1e-3, 100.0, Unit::Ohm).expect_err("1e300");
        assert!(!e.reason.contains("did you mean"), "{e}");
        // Every slip that lands in the range, likeliest first.
        let e = plausible("tip_throw_m", 16.0, 0.005, 0.5, Unit::Metre).expect_err("16 m");
        assert!(
            e.reason
                .contains("did you mean 0.016 m or 0.16 m? 16 looks like millimetres or centimetres"),
            "{e}"
        );
        for (value, lo, hi, unit, says) in [
            (
                90.0,
                0.05,
                1.0,
                Unit::Fraction,
                "did you mean 0.9? 90 looks like percent",
            ),
            (
                2000.0,
                0.1,
                60.0,
                Unit::Second,
                "did you mean 2 s? 2000 looks like milliseconds",
            ),
            (
                293.0,
                -50.0,
                80.0,
                Unit::Celsius,
                "did you mean 19.85 °C? 293 looks like kelvin",
            ),
            (
                210.0,
                1e9,
                1e12,
                Unit::Pascal,
                "did you mean 210000000000 Pa? 210 looks like gigapascals",
            ),
            (
                2.1e8,
                1e9,
                1e12,
                Unit::Pascal,
                "did you mean 210000000000 Pa? 210000000 looks like kilopascals",
            ),
            (
                0.393,
                0.0,
                0.01,
                Unit::PerKelvin,
                "did you mean 0.00393 1/K? 0.393 looks like percent per kelvin",
            ),
            (
                5.0,
                1e-7,
                1.0,
                Unit::KilogramSquareMetre,
                "did you mean 0.0005 kg·m² or 0.0000005 kg·m²? 5 looks like kg·cm² or g·cm²",
            ),
            (
                45.0,
                1e-3,
                10.0,
                Unit::NewtonMetrePerAmpere,
                "did you mean 0.45 N·m/A or 0.045 N·m/A? 45 looks like N·cm/A or mN·m/A",
            ),
            (
                0.02,
                1.0,
                1e4,
                Unit::Ratio,
                "did you mean 50? 0.02 looks like the ratio the other way up",
            ),
        ] {
            let e = plausible("x", value, lo, hi, unit).expect_err("implausible");
            assert!(e.reason.contains(says), "{value}: {e}");
        }
        // 47 V/krpm is 0.449 V·s/rad.
        let e = plausible("x", 47.0, 1e-3, 10.0, Unit::VoltSecondPerRadian).expect_err("V/krpm");
        assert!(
            e.reason.contains("did you mean 0.4488") && e.reason.contains("looks like V/krpm"),
            "{e}"
        );
        assert!(plausible("x", f64::NAN, 0.0, 1.0, Unit::Other).is_err());
        assert!(plausible("x", 0.5, 0.0, 1.0, Unit::Other).is_ok());
    }
}
