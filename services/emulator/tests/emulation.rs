//! Offline emulation: physically consistent throws, determinism, faults as specified.

use repoint_api::BearerNumber;
use repoint_api::{DriveStatus, Event, EventMessage, Position, TelemetryBatch};
use repoint_emulator::fleet::{FleetConfig, OFFLINE_EPOCH_NS};
use repoint_emulator::{Scenario, run_offline};

fn run(cfg: &FleetConfig, scenario: &Scenario, seconds: f64) -> (Vec<TelemetryBatch>, Vec<EventMessage>, f64) {
    let mut fleet = cfg.build(scenario, OFFLINE_EPOCH_NS).expect("fleet");
    let (mut batches, mut events) = (Vec::new(), Vec::new());
    run_offline(
        &mut fleet,
        seconds,
        cfg.rate_hz,
        |b| batches.push(b.clone()),
        |e| events.push(e.clone()),
    )
    .expect("runs");
    let energy = fleet[0].sim().ledger().electrical_in_j;
    (batches, events, energy)
}

fn one_switch() -> FleetConfig {
    FleetConfig {
        switches: 1,
        throw_interval_s: 4.0,
        ..FleetConfig::default()
    }
}

#[test]
fn an_emulated_throw_is_physically_consistent() {
    let cfg = one_switch();
    let (batches, events, energy) = run(&cfg, &Scenario::default(), 3.0);
    // One throw, commanded at 0.5 s, normal to reverse.
    let commanded: Vec<_> = events
        .iter()
        .filter(|e| matches!(e.event, Event::ThrowCommanded { .. }))
        .collect();
    assert_eq!(commanded.len(), 1);
    let t0 = commanded[0].t_ns;
    let locked = events
        .iter()
        .find(|e| {
            e.event
                == Event::Detection {
                    position: Position::Reverse,
                    locked: true,
                }
        })
        .expect("locked reverse");
    let throw_s = (locked.t_ns - t0) as f64 * 1e-9;
    assert!(throw_s > 1.0 && throw_s <= 2.0, "throw took {throw_s} s");
    // Cam angle from 0 to π in the telemetry of every bearer.
    for bearer in 1..=3u8 {
        let cams: Vec<f32> = batches
            .iter()
            .filter(|b| b.bearer == bearer)
            .flat_map(|b| b.samples.iter().map(|s| s.cam_angle_rad))
            .collect();
        assert!(cams[0].abs() < 0.01, "starts normal");
        assert!(
            (cams[cams.len() - 1] - std::f32::consts::PI).abs() < 0.02,
            "ends reverse"
        );
    }
    // Electrical energy: the integral of measured V·I over the throw agrees with the plant's.
    let dt = 1.0 / cfg.rate_hz;
    let measured: f64 = batches
        .iter()
        .flat_map(|b| b.samples.iter())
        .map(|s| f64::from(s.terminal_voltage_v) * f64::from(s.current_a) * dt)
        .sum();
    assert!(
        (measured - energy).abs() < 0.03 * energy,
        "telemetry {measured} J vs plant {energy} J"
    );
    // Statuses follow the throw.
    let statuses: Vec<DriveStatus> = batches
        .iter()
        .flat_map(|b| b.samples.iter().map(|s| s.drive_status))
        .collect();
    assert!(statuses.contains(&DriveStatus::Running) && statuses.contains(&DriveStatus::Idle));
    // Every batch passes the contract's own validation.
    for b in &batches {
        b.validate(None).expect("emulated telemetry is valid");
    }
}

#[test]
fn the_same_seed_gives_the_same_telemetry() {
    let cfg = one_switch();
    let (a, _, _) = run(&cfg, &Scenario::default(), 1.0);
    let (b, _, _) = run(&cfg, &Scenario::default(), 1.0);
    assert_eq!(a, b);
    let (c, _, _) = run(&FleetConfig { seed: 2, ..cfg }, &Scenario::default(), 1.0);
    assert_ne!(a, c);
}

#[test]
fn faults_take_effect_as_the_scenario_says() {
    let scenario = Scenario::from_toml(
        r#"
        [[fault]]
        switch = "sw-001"
        bearer = 3
        kind = "bearer_failure"
        start_throw = 1

        [[fault]]
        switch = "sw-001"
        bearer = 1
        kind = "sensor_dropout"
        start_throw = 0
        duration_s = 0.2

        [[fault]]
        switch = "sw-001"
        bearer = 2
        kind = "sensor_stuck"
        channel = "cam_angle"
        start_throw = 0
        duration_s = 5.0
        "#,
    )
    .expect("valid scenario");
    let cfg = FleetConfig {
        switches: 1,
        throw_interval_s: 3.0,
        ..FleetConfig::default()
    };
    let (batches, events, _) = run(&cfg, &scenario, 6.0);
    // Bearer 3 trips at the second throw (t = 3.5 s) and reports it.
    assert!(events.iter().any(|e| e.event
        == Event::DriveFault {
            bearer: BearerNumber::new(3).expect("valid"),
            tripped: true
        }));
    let last3 = batches.iter().rfind(|b| b.bearer == 3).expect("bearer 3 telemetry");
    assert_eq!(last3.samples[0].drive_status, DriveStatus::Tripped);
    // The switch still throws back to normal on two bearers.
    assert!(events.iter().any(|e| e.event
        == Event::Detection {
            position: Position::Normal,
            locked: true
        }));
    // Bearer 1 goes silent for 0.2 s from the first throw: a gap in its sequence numbers.
    let seqs: Vec<u64> = batches
        .iter()
        .filter(|b| b.bearer == 1)
        .flat_map(|b| b.samples.iter().map(|s| s.seq))
        .collect();
    let gap = seqs.windows(2).map(|w| w[1] - w[0]).max().expect("samples");
    assert!((190..=210).contains(&gap), "dropout gap of {gap} samples");
    // Bearer 2's cam angle is frozen during the first throw.
    let cams: Vec<f32> = batches
        .iter()
        .filter(|b| b.bearer == 2)
        .flat_map(|b| b.samples.iter().map(|s| s.cam_angle_rad))
        .collect();
    assert!(cams[1000..2500].iter().all(|c| *c == cams[1000]));
    // Bad scenarios are refused with the field named.
    let bad =
        Scenario::from_toml("[[fault]]\nswitch = \"sw-009\"\nbearer = 1\nkind = \"friction_rise\"\nmagnitude = 2.0\n")
            .expect("parses");
    let e = cfg.build(&bad, OFFLINE_EPOCH_NS).err().expect("refused");
    assert!(e.to_string().contains("fault[0].switch"), "{e}");
    // A bearer number that is none is refused as the file is read, by its path.
    let e = Scenario::from_toml(
        "[[fault]]\nswitch = \"sw-001\"\nbearer = 1\nkind = \"friction_rise\"\n[[fault]]\nbearer = 0\nkind = \"obstruction\"\n",
    )
    .expect_err("no bearer 0");
    assert_eq!(
        (e.field.as_str(), e.reason.as_str()),
        ("fault[1].bearer", "out_of_range in `bearer`: must be 1 to 16, got 0")
    );
}

#[test]
fn the_shipped_scenario_is_valid_and_runs() {
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/every-fault.toml")).expect("file");
    let scenario = Scenario::from_toml(&text).expect("parses");
    let cfg = FleetConfig {
        switches: 3,
        throw_interval_s: 3.0,
        ..FleetConfig::default()
    };
    // Its faults start after the baseline and are spaced: the drive trip is at
    // sw-003's throw 22, at 3 s a throw some 70 s in.
    let (batches, events, _) = run(&cfg, &scenario, 80.0);
    assert!(events.iter().any(|e| e.switch == "sw-003"
        && e.event
            == Event::DriveFault {
                bearer: BearerNumber::new(2).expect("valid"),
                tripped: true
            }));
    assert!(batches.len() > 20_000);
}

#[test]
fn a_repaired_drive_rejoins_without_a_transient() {
    // Bearer 2 trips for one throw and is repaired at the next.
    let scenario = Scenario::from_toml(
        r#"
        [[fault]]
        switch = "sw-001"
        bearer = 2
        kind = "bearer_failure"
        start_throw = 1
        duration_s = 2.0
        "#,
    )
    .expect("valid scenario");
    let cfg = FleetConfig {
        switches: 1,
        throw_interval_s: 3.0,
        ..FleetConfig::default()
    };
    let (batches, events, _) = run(&cfg, &scenario, 10.0);
    assert!(events.iter().any(|e| e.event
        == Event::DriveFault {
            bearer: BearerNumber::new(2).expect("valid"),
            tripped: false
        }));
    let sw = repoint_plant::presets::case_study();
    let limit = sw.params.drive.current_limit_a;
    for b in batches.iter().filter(|b| b.bearer == 2) {
        for s in &b.samples {
            assert!(
                f64::from(s.current_a).abs() <= 1.1 * limit,
                "bearer 2 at {} A against a {limit} A limit",
                s.current_a
            );
        }
    }
    // The cam moves smoothly: no jump beyond what 1 ms of travel allows.
    let cams: Vec<f32> = batches
        .iter()
        .filter(|b| b.bearer == 2)
        .flat_map(|b| b.samples.iter().map(|s| s.cam_angle_rad))
        .collect();
    let jump = cams.windows(2).map(|w| (w[1] - w[0]).abs()).fold(0.0, f32::max);
    assert!(jump < 0.02, "cam jumped {jump} rad in one sample");
}

#[test]
fn a_switch_whose_every_drive_tripped_is_commanded_and_does_not_move() {
    let scenario = Scenario::from_toml(
        r#"
        [[fault]]
        switch = "sw-001"
        bearer = 1
        kind = "bearer_failure"
        start_throw = 1
        "#,
    )
    .expect("valid scenario");
    let cfg = FleetConfig {
        switches: 1,
        preset: "lab-demonstrator".into(),
        throw_interval_s: 3.0,
        ..FleetConfig::default()
    };
    let (batches, events, _) = run(&cfg, &scenario, 7.0);
    let commanded = events
        .iter()
        .filter(|e| matches!(e.event, Event::ThrowCommanded { .. }))
        .count();
    assert!(commanded >= 2, "{commanded} throws commanded");
    // After the trip (second throw, 3.5 s) the cam stays where the first left it.
    let late: Vec<f32> = batches
        .iter()
        .filter(|b| b.samples[0].t_ns > OFFLINE_EPOCH_NS + 3_600_000_000)
        .flat_map(|b| b.samples.iter().map(|s| s.cam_angle_rad))
        .collect();
    assert!(!late.is_empty());
    let spread = late.iter().fold(f32::MIN, |a, c| a.max(*c)) - late.iter().fold(f32::MAX, |a, c| a.min(*c));
    assert!(spread < 0.01, "the cam moved {spread} rad with its drive tripped");
}

#[test]
fn a_slow_telemetry_rate_still_throws_where_it_should() {
    // 100 Hz telemetry steps the plant at 10 ms: ten sub-steps of the drive's 1 ms
    // period each, so every throw locks where it was sent (it diverged before).
    let cfg = FleetConfig {
        rate_hz: 100.0,
        batch_samples: 10,
        ..one_switch()
    };
    let (_, events, _) = run(&cfg, &Scenario::default(), 26.0);
    let locks: Vec<Position> = events
        .iter()
        .filter_map(|e| match e.event {
            Event::Detection { position, locked: true } => Some(position),
            _ => None,
        })
        .collect();
    assert!(locks.len() >= 6, "{locks:?}");
    for (k, p) in locks.iter().enumerate() {
        let expect = if k % 2 == 0 {
            Position::Reverse
        } else {
            Position::Normal
        };
        assert_eq!(*p, expect, "throw {}: {locks:?}", k + 1);
    }
}

#[test]
fn a_repaired_bearer_rejoins_without_a_reading_the_service_would_refuse() {
    // A failure on for one throw in two: each repair re-seats the model's motor
    // on its cam, a jump no encoder makes; its speed reading stays in range.
    let scenario = Scenario::from_toml(
        r#"
        [[fault]]
        switch = "sw-001"
        bearer = 3
        kind = "bearer_failure"
        start_throw = 1
        on_throws = 1
        off_throws = 1
        "#,
    )
    .expect("parses");
    let (batches, events, _) = run(&one_switch(), &scenario, 30.0);
    let repairs = (events.iter())
        .filter(|e| matches!(e.event, Event::DriveFault { tripped: false, .. }))
        .count();
    assert!(repairs >= 2, "{repairs} repairs");
    for b in &batches {
        assert!(b.validate(None).is_ok(), "{:?}", b.validate(None));
    }
}
