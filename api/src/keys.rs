//! Key expressions.
//!
//! ```text
//! repoint/{site}/{switch}/bearer/{n}/telemetry   one bearer's sample batches
//! repoint/{site}/{switch}/events                 throw commanded, detection and lock
//! repoint/{site}/{switch}/command                requests to throw
//! repoint/{site}/{switch}/alarms                 the twin service's alarm changes
//! ```
//!
//! Site and switch ids: 1 to 64 characters from `a-z 0-9 _ -`, starting with a
//! letter or digit (no `/`, `*`, `$`, `?`, `#`, which Zenoh reserves, and no
//! upper case, so one switch cannot appear under two spellings). Bearers are
//! numbered from 1 to 16.

use crate::error::{ApiError, Reason};

pub const PREFIX: &str = "repoint";
pub const MAX_ID_LEN: usize = 64;
pub const MAX_BEARERS: u8 = 16;

/// Every telemetry key of every switch.
pub const ALL_TELEMETRY: &str = "repoint/*/*/bearer/*/telemetry";

/// Every event key of every switch.
pub const ALL_EVENTS: &str = "repoint/*/*/events";

/// A parsed key expression.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Key {
    Telemetry { site: String, switch: String, bearer: u8 },
    Events { site: String, switch: String },
    Command { site: String, switch: String },
    Alarms { site: String, switch: String },
}

pub fn telemetry(site: &str, switch: &str, bearer: u8) -> String {
    format!("{PREFIX}/{site}/{switch}/bearer/{bearer}/telemetry")
}

/// Every telemetry key of one site's switches.
pub fn site_telemetry(site: &str) -> String {
    format!("{PREFIX}/{site}/*/bearer/*/telemetry")
}

/// Every event key of one site's switches.
pub fn site_events(site: &str) -> String {
    format!("{PREFIX}/{site}/*/events")
}

pub fn events(site: &str, switch: &str) -> String {
    format!("{PREFIX}/{site}/{switch}/events")
}

pub fn command(site: &str, switch: &str) -> String {
    format!("{PREFIX}/{site}/{switch}/command")
}

pub fn alarms(site: &str, switch: &str) -> String {
    format!("{PREFIX}/{site}/{switch}/alarms")
}

/// Check a site or switch id; `what` names it in the error.
pub fn validate_id(what: &str, id: &str) -> Result<(), ApiError> {
    let bad = |detail: String| Err(ApiError::new(Reason::MalformedKey, what, detail));
    if id.is_empty() || id.len() > MAX_ID_LEN {
        return bad(format!("must be 1 to {MAX_ID_LEN} characters, got {}", id.len()));
    }
    if !id.as_bytes()[0].is_ascii_alphanumeric() {
        return bad(format!("`{id}` must start with a letter or digit"));
    }
    if let Some(c) = id
        .chars()
        .find(|c| !(c.is_ascii_lowercase() || c.is_ascii_digit() || *c == '_' || *c == '-'))
    {
        return bad(format!("`{id}` contains `{c}`; allowed: a-z 0-9 _ -"));
    }
    Ok(())
}

impl Key {
    pub fn parse(key: &str) -> Result<Key, ApiError> {
        let bad = |detail: &str| Err(ApiError::new(Reason::MalformedKey, "key", format!("`{key}`: {detail}")));
        let parts: Vec<&str> = key.split('/').collect();
        if parts.first() != Some(&PREFIX) {
            return bad("must start with `repoint/`");
        }
        let (site, switch) = match (parts.get(1), parts.get(2)) {
            (Some(s), Some(w)) => (*s, *w),
            _ => return bad("missing site or switch"),
        };
        validate_id("key.site", site)?;
        validate_id("key.switch", switch)?;
        let (site, switch) = (site.to_string(), switch.to_string());
        match &parts[3..] {
            ["bearer", n, "telemetry"] => {
                // One spelling per bearer: decimal digits, no sign, no leading zero.
                let canonical = !n.is_empty() && n.bytes().all(|c| c.is_ascii_digit()) && !n.starts_with('0');
                let bearer: u8 = n.parse().ok().filter(|_| canonical).ok_or_else(|| {
                    ApiError::new(
                        Reason::MalformedKey,
                        "key.bearer",
                        format!("`{n}` is not a bearer number"),
                    )
                })?;
                if bearer == 0 || bearer > MAX_BEARERS {
                    return Err(ApiError::new(
                        Reason::MalformedKey,
                        "key.bearer",
                        format!("must be 1 to {MAX_BEARERS}, got {bearer}"),
                    ));
                }
                Ok(Key::Telemetry { site, switch, bearer })
            }
            ["events"] => Ok(Key::Events { site, switch }),
            ["command"] => Ok(Key::Command { site, switch }),
            ["alarms"] => Ok(Key::Alarms { site, switch }),
            _ => bad("expected `.../bearer/{n}/telemetry`, `.../events`, `.../command` or `.../alarms`"),
        }
    }
}
