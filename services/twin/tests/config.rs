//! The example configuration in deploy/ is valid and its documented estimator and
//! health values are the defaults (so the document stays true).

#[test]
fn the_deploy_example_parses_and_documents_the_defaults() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../deploy/repoint.toml");
    let text = std::fs::read_to_string(path).expect("deploy/repoint.toml");
    let cfg = repoint_twin::ServiceConfig::from_toml(&text).expect("valid");
    let defaults = repoint_twin::ServiceConfig::default();
    assert_eq!(cfg.estimator, defaults.estimator);
    assert_eq!(cfg.health, defaults.health);
    assert_eq!(cfg.sequencer, defaults.sequencer);
    assert_eq!(cfg.rerun, defaults.rerun);
    assert_eq!(cfg.fleet, defaults.fleet);
    assert_eq!(cfg.switches.len(), 1);
}

#[test]
fn the_fleet_examples_parse_and_rank_the_standby_below_the_regions() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../deploy/fleet");
    let read = |name: &str| {
        let text = std::fs::read_to_string(format!("{dir}/{name}.toml")).expect("example present");
        repoint_twin::ServiceConfig::from_toml(&text).expect("valid")
    };
    let (north, south, standby) = (read("north"), read("south"), read("standby"));
    for (c, name) in [(&north, "north"), (&south, "south"), (&standby, "standby")] {
        assert_eq!(c.fleet.instance.as_deref(), Some(name));
        assert_eq!(c.bus.lease_ms, Some(3000));
    }
    assert!(standby.fleet.priority < north.fleet.priority && north.fleet.priority == south.fleet.priority);
    assert_eq!(standby.fleet.sites, ["*"]);
}

#[test]
fn a_bad_fleet_setting_is_named() {
    for (text, field) in [
        ("[fleet]\ninstance = \"North\"\n", "fleet.instance"),
        ("[fleet]\nsites = [\"a/b\"]\n", "fleet.sites[0]"),
        ("[fleet]\nsites = [\"\"]\n", "fleet.sites[0]"),
        ("[fleet]\nquery_timeout_ms = 0\n", "fleet.query_timeout_ms"),
        ("[fleet]\ntakeover_step_s = -1.0\n", "fleet.takeover_step_s"),
        ("[fleet]\nreplica_interval_s = nan\n", "fleet.replica_interval_s"),
    ] {
        let e = repoint_twin::ServiceConfig::from_toml(text).expect_err(text);
        assert!(e.to_string().contains(field), "{text}: {e}");
    }
}

#[test]
fn a_bad_key_is_named() {
    let e = repoint_twin::ServiceConfig::from_toml("[health]\nfriction_ratio = [1.3]\n").expect_err("refused");
    assert!(e.to_string().contains("friction_ratio"), "{e}");
}

#[test]
fn a_bad_sequencer_setting_is_named() {
    let e = repoint_twin::ServiceConfig::from_toml("[sequencer]\nreorder_window_s = -1.0\n").expect_err("refused");
    assert!(e.to_string().contains("sequencer.reorder_window_s"), "{e}");
}

#[test]
fn tokens_have_roles_and_never_show_in_a_debug_print() {
    use repoint_twin::config::Role;
    let text = r#"
auth_tokens = ["admin-token-0123456789", { token = "reader-token-0123456789", role = "read" }]
read_needs_token = true
"#;
    let cfg = repoint_twin::ServiceConfig::from_toml(text).expect("valid");
    let roles: Vec<Role> = cfg.auth_tokens.iter().map(|t| t.role()).collect();
    assert_eq!(roles, [Role::Admin, Role::Read]);
    let shown = format!("{cfg:?}");
    assert!(
        !shown.contains("admin-token") && !shown.contains("reader-token"),
        "{shown}"
    );
    let e = repoint_twin::ServiceConfig::from_toml(r#"auth_tokens = [{ token = "short", role = "read" }]"#)
        .expect_err("refused");
    assert!(e.to_string().contains("auth_tokens[0]"), "{e}");
    let e =
        repoint_twin::ServiceConfig::from_toml(r#"auth_tokens = [{ token = "x-0123456789abcdef", role = "root" }]"#)
            .expect_err("refused");
    assert!(e.to_string().contains("auth_tokens"), "{e}");
}

/// Each bad value is reported under the key the user wrote, with why: reversed
/// thresholds, a zero queue, too few rail points.
#[test]
fn a_bad_value_is_reported_under_its_own_key() {
    for (text, field, why) in [
        (
            "[health]\nfriction_ratio = [1.7, 1.3]\n",
            "health.friction_ratio",
            "reversed",
        ),
        ("[health]\nload_ratio = [0.9, 1.6]\n", "health.load_ratio", "above 1"),
        (
            "[health]\nmissing_fraction = [0.1, 2.0]\n",
            "health.missing_fraction",
            "at most 1",
        ),
        ("store_queue = 0\n", "store_queue", "> 0"),
        ("store_batch_rows = 0\n", "store_batch_rows", "> 0"),
        ("[rerun]\nrail_points = 1\n", "rerun.rail_points", "2 to 1000"),
        ("[rerun]\nexaggeration = 0.5\n", "rerun.exaggeration", "1 (true size)"),
    ] {
        let e = repoint_twin::ServiceConfig::from_toml(text)
            .expect_err(text)
            .to_string();
        assert!(e.contains(&format!("`{field}`")) && e.contains(why), "{text}: {e}");
    }
}
