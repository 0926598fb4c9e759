//! Identifiers: a site, a switch, a service instance, a bearer. Each is checked
//! once, where it is made (parsed from a key, decoded from a message, read from a
//! configuration), so a value of one of these types is always valid and the
//! rest of the code never checks it again or mixes one kind with another.
//!
//! Site, switch and instance ids: 1 to 64 characters from `a-z 0-9 _ -`,
//! starting with a letter or digit (no `/`, `*`, `$`, `?`, `#`, which Zenoh
//! reserves, and no upper case, so one switch cannot appear under two
//! spellings). Bearers are numbered from 1 to `MAX_BEARERS`, in order of distance
//! from the rail anchor.

use std::fmt;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::error::{ApiError, Reason};

pub const MAX_ID_LEN: usize = 64;
pub const MAX_BEARERS: u8 = 16;

/// Check a site, switch or instance id; `field` names it in the error.
fn check_id(field: &str, id: &str) -> Result<(), ApiError> {
    let bad = |detail: String| Err(ApiError::new(Reason::MalformedKey, field, detail));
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

// Held as `Arc<str>`: ids travel with every record, frame and log line, and
// a clone is then a count, not an allocation.
macro_rules! id_type {
    ($(#[$doc:meta])* $name:ident, $field:literal) => {
        $(#[$doc])*
        #[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
        #[serde(try_from = "String", into = "String")]
        pub struct $name(Arc<str>);

        impl $name {
            /// Checked; an error names the field as
            #[doc = concat!("`", $field, "`.")]
            pub fn new(id: &str) -> Result<Self, ApiError> {
                Self::parse_as($field, id)
            }

            /// Checked; an error names the field as `field` (`key.site`, say).
            pub fn parse_as(field: &str, id: &str) -> Result<Self, ApiError> {
                check_id(field, id)?;
                Ok(Self(id.into()))
            }

            pub fn as_str(&self) -> &str {
                &self.0
            }
        }

        impl TryFrom<String> for $name {
            type Error = ApiError;
            fn try_from(s: String) -> Result<Self, ApiError> {
                check_id($field, &s)?;
                Ok(Self(s.into()))
            }
        }

        impl std::str::FromStr for $name {
            type Err = ApiError;
            fn from_str(s: &str) -> Result<Self, ApiError> {
                Self::new(s)
            }
        }

        impl From<$name> for String {
            fn from(i: $name) -> String {
                i.0.to_string()
            }
        }

        impl std::ops::Deref for $name {
            type Target = str;
            fn deref(&self) -> &str {
                &self.0
            }
        }

        impl AsRef<str> for $name {
            fn as_ref(&self) -> &str {
                &self.0
            }
        }

        impl std::borrow::Borrow<str> for $name {
            fn borrow(&self) -> &str {
                &self.0
            }
        }

        impl PartialEq<str> for $name {
            fn eq(&self, other: &str) -> bool {
                &*self.0 == other
            }
        }

        impl PartialEq<&str> for $name {
            fn eq(&self, other: &&str) -> bool {
                &*self.0 == *other
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(&self.0)
            }
        }
    };
}

id_type!(
    /// A site: a group of switches, the unit a fleet of services shares out.
    SiteId,
    "site"
);
id_type!(
    /// A switch within its site.
    SwitchId,
    "switch"
);
id_type!(
    /// An instance of the twin service, named in its configuration.
    InstanceId,
    "instance"
);

/// A switch: its site and its id there.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct SwitchRef {
    pub site: SiteId,
    pub switch: SwitchId,
}

impl SwitchRef {
    pub fn new(site: SiteId, switch: SwitchId) -> Self {
        Self { site, switch }
    }
}

/// `site/switch`, as logs, messages and the command line write it.
impl std::str::FromStr for SwitchRef {
    type Err = ApiError;
    fn from_str(s: &str) -> Result<Self, ApiError> {
        let Some((site, switch)) = s.split_once('/') else {
            return Err(ApiError::new(
                Reason::MalformedKey,
                "switch",
                format!("`{s}`: give it as site/switch, e.g. site-1/sw-002"),
            ));
        };
        Ok(Self::new(SiteId::new(site)?, SwitchId::new(switch)?))
    }
}

impl fmt::Display for SwitchRef {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.site, self.switch)
    }
}

/// A bearer's number, 1 to `MAX_BEARERS`. Models and arrays index bearers from
/// 0 (`index`); messages, keys, logs and people count them from 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(try_from = "u8", into = "u8")]
pub struct BearerNumber(u8);

impl BearerNumber {
    pub const FIRST: BearerNumber = BearerNumber(1);

    /// Checked; an error (`out_of_range`) names the field as `bearer`.
    pub fn new(n: u8) -> Result<Self, ApiError> {
        Self::parse_as("bearer", n)
    }

    /// Checked; an error names the field as `field`.
    pub fn parse_as(field: &str, n: u8) -> Result<Self, ApiError> {
        if n == 0 || n > MAX_BEARERS {
            return Err(ApiError::new(
                Reason::OutOfRange,
                field,
                format!("must be 1 to {MAX_BEARERS}, got {n}"),
            ));
        }
        Ok(Self(n))
    }

    /// The bearer at 0-based `index`, if there can be one.
    pub fn from_index(index: usize) -> Result<Self, ApiError> {
        match index.checked_add(1).and_then(|n| u8::try_from(n).ok()) {
            Some(n) => Self::new(n),
            None => Err(ApiError::new(
                Reason::OutOfRange,
                "bearer",
                format!("index {index} is past bearer {MAX_BEARERS}"),
            )),
        }
    }

    /// The bearer at 0-based `index` of a switch's model. A switch has at most
    /// `MAX_BEARERS` (the plant model refuses more: `repoint_plant::switch::MAX_BEARERS`),
    /// so an index past it is a bug, and panics.
    pub fn at(index: usize) -> Self {
        Self::from_index(index).expect("a switch has at most MAX_BEARERS bearers")
    }

    /// The `count` bearers of a switch, from 1 (at most `MAX_BEARERS`).
    pub fn first(count: usize) -> impl Iterator<Item = BearerNumber> {
        (1..=count.min(usize::from(MAX_BEARERS)) as u8).map(BearerNumber)
    }

    pub fn get(self) -> u8 {
        self.0
    }

    /// 0-based, for arrays and models.
    pub fn index(self) -> usize {
        usize::from(self.0 - 1)
    }
}

impl TryFrom<u8> for BearerNumber {
    type Error = ApiError;
    fn try_from(n: u8) -> Result<Self, ApiError> {
        Self::new(n)
    }
}

impl From<BearerNumber> for u8 {
    fn from(b: BearerNumber) -> u8 {
        b.0
    }
}

impl PartialEq<u8> for BearerNumber {
    fn eq(&self, n: &u8) -> bool {
        self.0 == *n
    }
}

impl fmt::Display for BearerNumber {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_checked_where_made() {
        assert_eq!(SiteId::new("north-1").map(|s| s.to_string()), Ok("north-1".into()));
        for bad in ["", "North", "a/b", "-a", "a*", &"x".repeat(65)] {
            let e = SiteId::new(bad).expect_err(bad);
            assert_eq!((e.reason, e.field.as_str()), (Reason::MalformedKey, "site"), "{bad}");
            let e = SwitchId::parse_as("key.switch", bad).expect_err(bad);
            assert_eq!(e.field, "key.switch");
        }
    }

    #[test]
    fn a_switch_is_written_site_slash_switch() {
        let sw: SwitchRef = "site-1/sw-002".parse().expect("valid");
        assert_eq!((sw.site.as_str(), sw.switch.as_str()), ("site-1", "sw-002"));
        assert_eq!(sw.to_string(), "site-1/sw-002");
        for (bad, field) in [
            ("site-1", "switch"),
            ("Site/sw", "site"),
            ("site/sw/x", "switch"),
            ("/sw", "site"),
        ] {
            assert_eq!(bad.parse::<SwitchRef>().expect_err(bad).field, field, "{bad}");
        }
    }

    #[test]
    fn ids_round_trip_through_json_and_refuse_bad_ones() {
        let s: SwitchId = serde_json::from_str("\"sw-101\"").expect("valid");
        assert_eq!(serde_json::to_string(&s).ok().as_deref(), Some("\"sw-101\""));
        let e = serde_json::from_str::<SwitchId>("\"SW\"").expect_err("upper case");
        assert!(e.to_string().contains("malformed_key in `switch`"), "{e}");
    }

    #[test]
    fn bearer_numbers_count_from_one_and_index_from_zero() {
        for n in 1..=MAX_BEARERS {
            let b = BearerNumber::new(n).expect("in range");
            assert_eq!((b.get(), b.index()), (n, usize::from(n) - 1));
            assert_eq!(BearerNumber::from_index(b.index()), Ok(b));
        }
        for n in [0, MAX_BEARERS + 1, u8::MAX] {
            let e = BearerNumber::new(n).expect_err("out of range");
            assert_eq!((e.reason, e.field.as_str()), (Reason::OutOfRange, "bearer"));
        }
        assert!(BearerNumber::from_index(usize::MAX).is_err());
        assert!(BearerNumber::from_index(16).is_err());
        assert_eq!(BearerNumber::at(2).get(), 3);
        assert!(std::panic::catch_unwind(|| BearerNumber::at(16)).is_err());
        assert_eq!(BearerNumber::first(3).map(u8::from).collect::<Vec<_>>(), [1, 2, 3]);
        assert_eq!(BearerNumber::first(99).count(), usize::from(MAX_BEARERS));
        assert!(serde_json::from_str::<BearerNumber>("0").is_err());
        assert_eq!(serde_json::from_str::<BearerNumber>("3").map(u8::from).ok(), Some(3));
    }
}
