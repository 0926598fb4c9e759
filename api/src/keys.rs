//! Key expressions.
//!
//! ```text
//! repoint/{site}/{switch}/bearer/{n}/telemetry   one bearer's sample batches
//! repoint/{site}/{switch}/events                 throw commanded, detection and lock
//! repoint/{site}/{switch}/command                requests to throw
//! repoint/{site}/{switch}/alarms                 the twin service's alarm changes
//! ```
//!
//! Ids and bearer numbers: `crate::ids`.

use crate::error::{ApiError, Reason};
use crate::ids::{BearerNumber, SiteId, SwitchId};
pub use crate::ids::{MAX_BEARERS, MAX_ID_LEN};

pub const PREFIX: &str = "repoint";

/// Every telemetry key of every switch.
pub const ALL_TELEMETRY: &str = "repoint/*/*/bearer/*/telemetry";

/// Every event key of every switch.
pub const ALL_EVENTS: &str = "repoint/*/*/events";

/// A parsed key expression.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Key {
    Telemetry {
        site: SiteId,
        switch: SwitchId,
        bearer: BearerNumber,
    },
    Events {
        site: SiteId,
        switch: SwitchId,
    },
    Command {
        site: SiteId,
        switch: SwitchId,
    },
    Alarms {
        site: SiteId,
        switch: SwitchId,
    },
}

pub fn telemetry(site: &SiteId, switch: &SwitchId, bearer: BearerNumber) -> String {
    format!("{PREFIX}/{site}/{switch}/bearer/{bearer}/telemetry")
}

/// Every telemetry key of one site's switches.
pub fn site_telemetry(site: &SiteId) -> String {
    format!("{PREFIX}/{site}/*/bearer/*/telemetry")
}

/// Every event key of one site's switches.
pub fn site_events(site: &SiteId) -> String {
    format!("{PREFIX}/{site}/*/events")
}

pub fn events(site: &SiteId, switch: &SwitchId) -> String {
    format!("{PREFIX}/{site}/{switch}/events")
}

pub fn command(site: &SiteId, switch: &SwitchId) -> String {
    format!("{PREFIX}/{site}/{switch}/command")
}

pub fn alarms(site: &SiteId, switch: &SwitchId) -> String {
    format!("{PREFIX}/{site}/{switch}/alarms")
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
        let site = SiteId::parse_as("key.site", site)?;
        let switch = SwitchId::parse_as("key.switch", switch)?;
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
                // Out of range in a key is a key outside the scheme.
                let bearer = BearerNumber::parse_as("key.bearer", bearer).map_err(|e| ApiError {
                    reason: Reason::MalformedKey,
                    ..e
                })?;
                Ok(Key::Telemetry { site, switch, bearer })
            }
            ["events"] => Ok(Key::Events { site, switch }),
            ["command"] => Ok(Key::Command { site, switch }),
            ["alarms"] => Ok(Key::Alarms { site, switch }),
            _ => bad("expected `.../bearer/{n}/telemetry`, `.../events`, `.../command` or `.../alarms`"),
        }
    }
}
