//! Switch definitions shipped with the model, each value sourced or justified in
//! the file itself.

use crate::error::ParamError;
use crate::switch::Switch;

/// A shipped switch definition.
pub struct Preset {
    pub name: &'static str,
    /// What it is, in a few words (`repoint presets`).
    pub about: &'static str,
    pub text: &'static str,
}

pub const PRESETS: &[Preset] = &[
    Preset {
        name: "case-study-mainline",
        about: "the paper's case-study mainline switch (a UK Type E equivalent)",
        text: include_str!("../presets/case-study-mainline.toml"),
    },
    Preset {
        name: "lab-demonstrator",
        about: "a lab-scale demonstrator: one actuator-bearer moving a single rail (all values assumed)",
        text: include_str!("../presets/lab-demonstrator.toml"),
    },
];

pub fn preset_text(name: &str) -> Option<&'static str> {
    PRESETS.iter().find(|p| p.name == name).map(|p| p.text)
}

/// Every preset's name, comma-separated (for error messages).
pub fn names() -> String {
    PRESETS.iter().map(|p| p.name).collect::<Vec<_>>().join(", ")
}

/// A preset switch, validated.
pub fn preset(name: &str) -> Result<Switch, ParamError> {
    let text = preset_text(name)
        .ok_or_else(|| ParamError::new("preset", format!("unknown preset `{name}` (have: {})", names())))?;
    Switch::from_toml(text)
}

/// The paper's case-study switch.
pub fn case_study() -> Switch {
    #[allow(clippy::expect_used)]
    preset("case-study-mainline").expect("the shipped case-study preset is valid")
}
