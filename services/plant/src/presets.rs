//! Switch definitions shipped with the model, each value sourced or justified in
//! the file itself.

use crate::error::ParamError;
use crate::switch::Switch;

/// (name, TOML text) of every preset.
pub const PRESETS: &[(&str, &str)] = &[
    (
        "case-study-mainline",
        include_str!("../presets/case-study-mainline.toml"),
    ),
    ("lab-demonstrator", include_str!("../presets/lab-demonstrator.toml")),
];

pub fn preset_text(name: &str) -> Option<&'static str> {
    PRESETS.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

/// A preset switch, validated.
pub fn preset(name: &str) -> Result<Switch, ParamError> {
    let text = preset_text(name).ok_or_else(|| {
        let names: Vec<_> = PRESETS.iter().map(|(n, _)| *n).collect();
        ParamError::new(
            "preset",
            format!("unknown preset `{name}` (have: {})", names.join(", ")),
        )
    })?;
    Switch::from_toml(text)
}

/// The paper's case-study switch.
pub fn case_study() -> Switch {
    #[allow(clippy::expect_used)]
    preset("case-study-mainline").expect("the shipped case-study preset is valid")
}
