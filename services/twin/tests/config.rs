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
    assert_eq!(cfg.switches.len(), 1);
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
