//! The fleet protocol: instances of the twin service that share one railway
//! over Zenoh. Each site is owned by one instance at a time; the others that may
//! host it keep its latest state, ready to take over.
//!
//! ```text
//! repoint-fleet/alive/{instance}/{priority}   liveliness token: the instance is up
//! repoint-fleet/owner/{site}/{priority}/{instance}
//!                                             liveliness token: it owns the site
//! repoint-fleet/info/{instance}               queryable: InstanceInfo (JSON)
//! repoint-fleet/state/{site}/{switch}         put + queryable: a switch's replica
//! repoint-fleet/rest/{instance}               queryable: a REST request answered there
//! ```
//!
//! A prefix of its own, so no site id (`fleet` included) can collide with the
//! `repoint/{site}/...` keys of the telemetry contract.

use serde::{Deserialize, Serialize};

use crate::error::{ApiError, Reason};
pub use crate::ids::InstanceId;
use crate::ids::{SiteId, SwitchId};

pub const PREFIX: &str = "repoint-fleet";

/// Which of two claimants of a site keeps it: the higher priority, then the
/// smaller id. A total order, so every instance reaches the same verdict.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Rank {
    pub priority: u32,
    pub instance: InstanceId,
}

impl Ord for Rank {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        // Better first: higher priority, then the smaller id.
        other
            .priority
            .cmp(&self.priority)
            .then_with(|| self.instance.cmp(&other.instance))
    }
}

impl PartialOrd for Rank {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

/// What an instance says of itself (`repoint-fleet/info/{instance}`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InstanceInfo {
    pub instance: InstanceId,
    pub priority: u32,
    /// Key expressions of the sites it may host, e.g. `north-*`.
    pub sites: Vec<String>,
    /// Its REST address, as configured.
    pub http: String,
    pub version: String,
}

pub fn alive(instance: &InstanceId, priority: u32) -> String {
    format!("{PREFIX}/alive/{instance}/{priority}")
}

pub const ALL_ALIVE: &str = "repoint-fleet/alive/*/*";

pub fn owner(site: &SiteId, rank: &Rank) -> String {
    format!("{PREFIX}/owner/{site}/{}/{}", rank.priority, rank.instance)
}

pub const ALL_OWNERS: &str = "repoint-fleet/owner/*/*/*";

pub fn info(instance: &InstanceId) -> String {
    format!("{PREFIX}/info/{instance}")
}

pub fn state(site: &SiteId, switch: &SwitchId) -> String {
    format!("{PREFIX}/state/{site}/{switch}")
}

pub const ALL_STATE: &str = "repoint-fleet/state/*/*";

/// The replicas of every switch of the sites `pattern` (a key expression of
/// one chunk) matches.
pub fn state_of(pattern: &str) -> String {
    format!("{PREFIX}/state/{pattern}/*")
}

pub fn rest(instance: &InstanceId) -> String {
    format!("{PREFIX}/rest/{instance}")
}

pub const ALL_REST: &str = "repoint-fleet/rest/*";

/// A token or reply key, parsed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FleetKey {
    Alive { instance: InstanceId, priority: u32 },
    Owner { site: SiteId, rank: Rank },
    State { site: SiteId, switch: SwitchId },
    Rest { instance: InstanceId },
    Info { instance: InstanceId },
}

impl FleetKey {
    pub fn parse(key: &str) -> Result<Self, ApiError> {
        let bad = |detail: &str| ApiError::new(Reason::MalformedKey, "key", format!("`{key}`: {detail}"));
        let parts: Vec<&str> = key.split('/').collect();
        if parts.first() != Some(&PREFIX) {
            return Err(bad("must start with `repoint-fleet/`"));
        }
        let priority = |p: &str| p.parse::<u32>().map_err(|_| bad("priority is not a number"));
        match parts[1..] {
            ["alive", i, p] => Ok(Self::Alive {
                instance: InstanceId::new(i)?,
                priority: priority(p)?,
            }),
            ["owner", site, p, i] => Ok(Self::Owner {
                site: SiteId::parse_as("key.site", site)?,
                rank: Rank {
                    priority: priority(p)?,
                    instance: InstanceId::new(i)?,
                },
            }),
            ["state", site, switch] => Ok(Self::State {
                site: SiteId::parse_as("key.site", site)?,
                switch: SwitchId::parse_as("key.switch", switch)?,
            }),
            ["rest", i] => Ok(Self::Rest {
                instance: InstanceId::new(i)?,
            }),
            ["info", i] => Ok(Self::Info {
                instance: InstanceId::new(i)?,
            }),
            _ => Err(bad("not a fleet key")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rank(p: u32, i: &str) -> Rank {
        Rank {
            priority: p,
            instance: InstanceId::new(i).expect("valid"),
        }
    }

    #[test]
    fn rank_prefers_priority_then_the_smaller_id() {
        let mut v = [rank(1, "a"), rank(5, "z"), rank(5, "b"), rank(3, "c")];
        v.sort();
        let order: Vec<_> = v.iter().map(|r| r.instance.as_str()).collect();
        assert_eq!(order, ["b", "z", "c", "a"]);
    }

    #[test]
    fn keys_round_trip_and_bad_ones_are_named() {
        let r = rank(7, "north-1");
        assert_eq!(
            FleetKey::parse(&owner(&SiteId::new("site-2").expect("valid"), &r)).expect("valid"),
            FleetKey::Owner {
                site: SiteId::new("site-2").expect("valid"),
                rank: r.clone()
            }
        );
        assert_eq!(
            FleetKey::parse(&alive(&r.instance, 7)).expect("valid"),
            FleetKey::Alive {
                instance: r.instance.clone(),
                priority: 7
            }
        );
        let e = FleetKey::parse("repoint-fleet/owner/site-2/x/north-1").expect_err("refused");
        assert!(e.to_string().contains("priority"), "{e}");
        let e = FleetKey::parse("repoint-fleet/alive/North/1").expect_err("refused");
        assert!(e.to_string().contains("instance"), "{e}");
        assert!(InstanceId::new("").is_err());
        let j: Result<InstanceId, _> = serde_json::from_str("\"a/b\"");
        assert!(j.is_err());
    }
}
