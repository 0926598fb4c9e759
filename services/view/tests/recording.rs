//! A twin's recording, written to an `.rrd` file and read back: its entities, its
//! timeline and its values (the cam angle series is the twin's own state).

use repoint_api::{SiteId, SwitchId};
use std::collections::BTreeMap;
use std::os::unix::process::CommandExt;
use std::sync::Arc;

use re_sdk::log::{Chunk, LogMsg};
use repoint_emulator::Scenario;
use repoint_emulator::fleet::{FleetConfig, OFFLINE_EPOCH_NS};
use repoint_emulator::switch::Output;
use repoint_twin_core::view::{ViewConfig, ViewSink};
use repoint_twin_core::{Twin, TwinConfig, TwinOutput};
use repoint_view::{RerunSink, TIMELINE};

/// Scalar series by entity path and series name (`path:name`, the names the
/// recording gives its series as static data): (time ns, value), in time order.
type Series = BTreeMap<String, Vec<(i64, f64)>>;

/// What a recording holds: its series, its entity paths, its blueprint's view
/// names, and whether that blueprint was made active.
#[derive(Default)]
struct Read {
    series: Series,
    entities: Vec<String>,
    views: Vec<String>,
    activated: bool,
    chunks: usize,
    rows: usize,
}

fn read_recording(path: &std::path::Path) -> Read {
    let file = std::io::BufReader::new(std::fs::File::open(path).expect("recording exists"));
    read_messages(re_log_encoding::DecoderApp::decode_lazy(file), true)
}

fn read_messages(msgs: impl Iterator<Item = Result<LogMsg, impl std::fmt::Debug>>, strict: bool) -> Read {
    let mut r = Read::default();
    let mut names: BTreeMap<String, Vec<String>> = BTreeMap::new();
    // Static data (the series' names) may come after the first rows: read it all first.
    let mut chunks = Vec::new();
    let scalars = re_sdk_types::archetypes::Scalars::descriptor_scalars().component;
    let series_names = re_sdk_types::archetypes::SeriesLines::descriptor_names().component;
    let view_names = re_sdk_types::blueprint::archetypes::ViewBlueprint::descriptor_display_name().component;
    for msg in msgs {
        let msg = match msg {
            Ok(m) => m,
            Err(e) if strict => panic!("does not decode: {e:?}"),
            Err(_) => break,
        };
        let (store, arrow) = match msg {
            LogMsg::ArrowMsg(store, arrow) => (store, arrow),
            LogMsg::BlueprintActivationCommand(c) => {
                r.activated |= c.make_active;
                continue;
            }
            LogMsg::SetStoreInfo(_) => continue,
        };
        let Ok(chunk) = Chunk::from_arrow_msg(&arrow) else {
            assert!(!strict, "a chunk");
            continue;
        };
        let path = chunk.entity_path().to_string().trim_start_matches('/').to_string();
        if store.kind() == re_sdk::StoreKind::Blueprint {
            for n in chunk.iter_slices::<String>(view_names) {
                r.views.extend(n.iter().map(|s| s.to_string()));
            }
            continue;
        }
        r.entities.push(path.clone());
        for n in chunk.iter_slices::<String>(series_names) {
            names.insert(path.clone(), n.iter().map(|s| s.to_string()).collect());
        }
        chunks.push((path, chunk));
    }
    for (path, chunk) in chunks {
        let Some(times) = chunk.timelines().get(&TIMELINE.into()) else {
            continue;
        };
        r.chunks += 1;
        r.rows += chunk.num_rows();
        let times: Vec<i64> = times.times_raw().to_vec();
        for (t, values) in times.iter().zip(chunk.iter_slices::<f64>(scalars)) {
            for (i, v) in values.iter().enumerate() {
                let name = names
                    .get(&path)
                    .and_then(|n| n.get(i))
                    .cloned()
                    .unwrap_or(i.to_string());
                if !v.is_nan() {
                    r.series.entry(format!("{path}:{name}")).or_default().push((*t, *v));
                }
            }
        }
    }
    for s in r.series.values_mut() {
        s.sort_by_key(|p| p.0);
    }
    r.entities.sort();
    r.entities.dedup();
    r
}

/// A sink saving to a new `.rrd` file: its directory (kept while it lives), the
/// file, the configuration and the sink.
fn saving_sink() -> (tempfile::TempDir, std::path::PathBuf, ViewConfig, Arc<RerunSink>) {
    let dir = tempfile::tempdir().expect("tempdir");
    let rrd = dir.path().join("twin.rrd");
    let cfg = ViewConfig {
        save: Some(rrd.clone()),
        ..ViewConfig::default()
    };
    let sink = RerunSink::start(&cfg).expect("sink");
    (dir, rrd, cfg, sink)
}

#[test]
fn a_twins_recording_reads_back_with_its_entities_timeline_and_values() {
    let (_dir, rrd, cfg, sink) = saving_sink();
    let view: Arc<dyn ViewSink> = sink.clone();
    let sw = repoint_plant::presets::case_study();
    let mut twin = Twin::new(&"site-1/sw-001".parse().expect("valid"), 0, sw, &TwinConfig::default()).expect("twin");
    twin.set_view(view, &cfg);

    let fleet = FleetConfig {
        switches: 1,
        throw_interval_s: 5.0,
        ..FleetConfig::default()
    };
    let mut em = fleet
        .build(&Scenario::default(), OFFLINE_EPOCH_NS)
        .expect("fleet")
        .remove(0);
    let (mut out, mut tout) = (Output::default(), TwinOutput::default());
    let steps = 3000; // 3 s: a whole throw, at a multiple of the 20-step decimation
    let mut last_t = 0;
    for _ in 0..steps {
        em.step(&mut out).expect("steps");
        for e in &out.events {
            twin.event(e);
        }
        for b in &out.batches {
            twin.ingest(b, &mut tout).expect("a bearer of the switch");
            last_t = last_t.max(b.samples.last().map_or(0, |s| s.t_ns));
        }
        out.clear();
    }
    let status = twin.status();
    sink.close();
    assert_eq!(sink.dropped(), 0);

    let r = read_recording(&rrd);
    let (series, entities) = (&r.series, &r.entities);
    for e in [
        "site-1/sw-001/scene/rails/switch",
        "site-1/sw-001/scene/rails/stock",
        "site-1/sw-001/scene/hoppers",
        "site-1/sw-001/log",
    ] {
        assert!(entities.iter().any(|x| x == e), "{e} missing from {entities:?}");
    }
    let cam = &series["site-1/sw-001/bearer/1/cam_angle_rad:model"];
    // Decimated to 50 Hz whatever the 1 kHz telemetry: one point per 20 samples.
    assert_eq!(cam.len(), steps / 20, "points");
    // On the telemetry timeline, ending at the last instant (the grid's time of the
    // last sample, within the sampling jitter), and matching the twin.
    let end = cam.last().map_or(0, |p| p.0);
    assert!((end - last_t).abs() < 500_000, "ends at {end}, last sample at {last_t}");
    let last = cam.last().map_or(f64::NAN, |p| p.1);
    assert!((last - status.bearers[0].model_cam_angle_rad).abs() < 1e-12, "{last}");
    assert!(last > 3.0, "the throw reached reverse: {last}");
    // After the judged throw: each scenario's toe gap beside the set-route limit.
    // The case study's hoppers all seat, so every scenario sets its route.
    let limit = series["site-1/sw-001/toe_gap_mm:set-route limit"]
        .last()
        .map_or(f64::NAN, |p| p.1);
    assert!((limit - 3.5).abs() < 1e-9, "{limit}");
    for scenario in ["all", "without bearer 3", "only bearer 1"] {
        let gap = &series[&format!("site-1/sw-001/toe_gap_mm:{scenario}")];
        let mm = gap.last().map_or(f64::NAN, |p| p.1);
        assert!((0.0..3.5).contains(&mm), "{scenario}: {mm} mm");
    }
    let measured = &series["site-1/sw-001/bearer/1/cam_angle_rad:measured"];
    assert!((measured.last().map_or(0.0, |p| p.1) - last).abs() < 0.01);
    for s in [
        "current_a:model",
        "current_a:measured",
        "estimate/friction:estimate",
        "estimate/friction:+1 σ",
        "temperature_c:motor",
    ] {
        assert!(
            series.contains_key(&format!("site-1/sw-001/bearer/3/{s}")),
            "{s} in {:?}",
            series.keys()
        );
    }
    // The layout came with it, made active, every view named for its switch.
    assert!(r.activated, "the blueprint was not made active");
    for v in [
        "site-1/sw-001: rails and hoppers, displacements ×3",
        "sw-001 bearer 2: current, A",
        "sw-001 bearer 3: friction / definition, ±1 σ",
        "Fleet: log of every switch",
    ] {
        assert!(r.views.iter().any(|x| x == v), "no view `{v}` in {:?}", r.views);
    }
}

/// The margins shown are the REST's (`Twin::margins`): the definition with each
/// bearer as found. A switch whose bearer 2 has twice its definition's friction,
/// so that the twin finds it so: taken from the model's switch instead, whose
/// bearers already carry the estimates, that friction would count four times.
#[test]
fn the_margins_shown_are_the_definition_as_found() {
    let (_dir, rrd, cfg, sink) = saving_sink();
    let definition = repoint_plant::presets::case_study();
    let mut truth = definition.clone();
    let worn = repoint_plant::condition::Condition {
        friction_factor: 2.0,
        ..Default::default()
    };
    truth.bearers[1] = worn.apply(&truth.bearers[1], 20.0);
    let mut twin = Twin::new(
        &"site-1/sw-001".parse().expect("valid"),
        0,
        definition,
        &TwinConfig::default(),
    )
    .expect("twin");
    twin.set_view(sink.clone(), &cfg);
    let mut em = repoint_emulator::EmulatedSwitch::new(
        SiteId::new("site-1").expect("valid"),
        SwitchId::new("sw-001").expect("valid"),
        truth,
        1000.0,
        10,
        repoint_emulator::sensors::SensorParams::default(),
        vec![],
        5,
        2.5,
        0.5,
        OFFLINE_EPOCH_NS,
    )
    .expect("emulator");
    let (mut out, mut tout) = (Output::default(), TwinOutput::default());
    // Five throws 2.5 s apart, the last one's margins drawn 2.3 s after its start:
    // stop at 12.8 s, before the next starts.
    for _ in 0..12_800 {
        em.step(&mut out).expect("steps");
        for e in &out.events {
            twin.event(e);
        }
        for b in &out.batches {
            twin.ingest(b, &mut tout).expect("a bearer of the switch");
        }
        out.clear();
    }
    let friction = twin.status().bearers[1].estimates.friction_factor;
    assert!(friction > 1.6, "bearer 2's friction found at {friction}");
    let live = twin.margins().expect("margins");
    sink.close();
    let r = read_recording(&rrd);
    for s in &live.scenarios {
        let name = &s.scenario.name;
        let shown = r.series[&format!("site-1/sw-001/margin_nm:{name}")]
            .last()
            .map_or(f64::NAN, |p| p.1);
        let min = (s.bearers.iter().map(|b| b.min_margin_nm)).fold(f64::INFINITY, f64::min);
        // Nothing the margins read has moved since the last throw's were drawn (the
        // old way was 0.4 % off on `all`).
        assert!(
            (shown - min).abs() <= 1e-9 * min.abs().max(1.0),
            "{name}: shown {shown} N·m against {min} N·m"
        );
    }
}

#[test]
fn a_full_queue_drops_and_counts_without_blocking() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cfg = ViewConfig {
        save: Some(dir.path().join("small.rrd")),
        queue: 4,
        ..ViewConfig::default()
    };
    let sink = RerunSink::start(&cfg).expect("sink");
    let offered = 20_000u64;
    offer_log_lines(&sink, offered);
    sink.close();
    assert!(
        sink.dropped() > 0,
        "a 4-deep queue took {offered} events without dropping"
    );
    assert_eq!(sink.dropped() + sink.logged(), offered);
}

#[test]
fn a_recorded_throw_replays_through_a_twin_into_a_recording() {
    use repoint_api::{BINARY_ENCODING, Encoding, encode_telemetry, keys};
    use repoint_emulator::record::{Recorded, Recorder, read};
    let dir = tempfile::tempdir().expect("tempdir");
    let mcap = dir.path().join("throw.mcap");
    let fleet = FleetConfig {
        switches: 1,
        throw_interval_s: 5.0,
        ..FleetConfig::default()
    };
    let mut em = fleet.build(&Scenario::default(), OFFLINE_EPOCH_NS).expect("fleet");
    let mut rec = Recorder::create(&mcap).expect("recorder");
    let mut batches = 0;
    repoint_emulator::fleet::run_offline(
        &mut em,
        3.0,
        1000.0,
        |b| {
            batches += 1;
            let t = b.samples[0].t_ns as u64;
            rec.write(&Recorded {
                key: keys::telemetry(&b.site, &b.switch, b.bearer),
                encoding: BINARY_ENCODING.into(),
                payload: encode_telemetry(b, Encoding::Binary).expect("encodes"),
                log_time_ns: t,
                publish_time_ns: t,
            })
            .expect("written");
        },
        |_| {},
    )
    .expect("runs");
    rec.finish().expect("finished");

    let recorded = read(&mcap).expect("reads");
    let rrd = dir.path().join("replay.rrd");
    let cfg = ViewConfig {
        save: Some(rrd.clone()),
        ..ViewConfig::default()
    };
    let stats = repoint_view::replay::replay(
        recorded
            .iter()
            .map(|r| (r.key.as_str(), r.encoding.as_str(), r.payload.as_slice())),
        &repoint_plant::presets::case_study(),
        &cfg,
    )
    .expect("replays");
    assert_eq!(stats.batches, batches);
    assert_eq!((stats.refused, stats.switches, stats.dropped), (0, 1, 0));
    let r = read_recording(&rrd);
    assert!(r.entities.iter().any(|e| e == "site-1/sw-001/scene/rails/switch"));
    let keys: Vec<_> = r.series.keys().filter(|k| k.contains("bearer/2/c")).collect();
    assert_eq!(
        r.series.get("site-1/sw-001/bearer/2/current_a:model").map(Vec::len),
        Some(3000 / 20),
        "{keys:?}"
    );
}

/// Against the real Rerun server from `pip install rerun-sdk==0.36.3`, run headless
/// as `rerun --port P --save FILE`: the stream arrives and is saved. Skipped (with a
/// note) where the `rerun` command is not installed.
#[test]
fn a_headless_rerun_receives_the_stream() {
    let Ok(version) = std::process::Command::new("rerun").arg("--version").output() else {
        eprintln!("skipped: no `rerun` command (pip install rerun-sdk==0.36.3)");
        return;
    };
    assert!(
        String::from_utf8_lossy(&version.stdout).contains("0.36"),
        "rerun 0.36 expected"
    );
    let dir = tempfile::tempdir().expect("tempdir");
    let saved = dir.path().join("viewer.rrd");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port");
    // Its own process group: `rerun` from pip is a wrapper around the real binary,
    // and the whole group must go when the test ends, pass or fail.
    let server = std::process::Command::new("rerun")
        .args(["--port", &port.to_string(), "--bind", "127.0.0.1", "--save"])
        .arg(&saved)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .process_group(0)
        .spawn()
        .expect("rerun starts");
    let _server = Group(server);
    let up = (0..100).any(|_| {
        std::thread::sleep(std::time::Duration::from_millis(100));
        std::net::TcpStream::connect(("127.0.0.1", port)).is_ok()
    });
    assert!(up, "rerun did not listen on {port}");

    let cfg = ViewConfig {
        connect: Some(format!("rerun+http://127.0.0.1:{port}/proxy")),
        ..ViewConfig::default()
    };
    let sink = RerunSink::start(&cfg).expect("sink");
    let view: Arc<dyn ViewSink> = sink.clone();
    let mut twin = Twin::new(
        &"site-1/sw-001".parse().expect("valid"),
        0,
        repoint_plant::presets::case_study(),
        &TwinConfig::default(),
    )
    .expect("twin");
    twin.set_view(view, &cfg);
    let fleet = FleetConfig {
        switches: 1,
        ..FleetConfig::default()
    };
    let mut em = fleet
        .build(&Scenario::default(), OFFLINE_EPOCH_NS)
        .expect("fleet")
        .remove(0);
    let (mut out, mut tout) = (Output::default(), TwinOutput::default());
    for _ in 0..2000 {
        em.step(&mut out).expect("steps");
        for b in &out.batches {
            twin.ingest(b, &mut tout).expect("a bearer of the switch");
        }
        out.clear();
    }
    sink.close();
    // Give the server a moment to write what it received, then stop it.
    let mut frames = 0;
    for _ in 0..50 {
        std::thread::sleep(std::time::Duration::from_millis(100));
        if saved.exists() {
            let r = read_recording_tolerant(&saved);
            frames = r
                .series
                .get("site-1/sw-001/bearer/1/cam_angle_rad:model")
                .map_or(0, Vec::len);
            if frames == 100 {
                break;
            }
        }
    }
    assert_eq!(frames, 100, "the viewer saved {frames} of 100 frames");
}

/// A child process group, killed when dropped.
struct Group(std::process::Child);

impl Drop for Group {
    fn drop(&mut self) {
        let _ = std::process::Command::new("kill")
            .args(["-KILL", "--", &format!("-{}", self.0.id())])
            .status();
        let _ = self.0.wait();
    }
}

/// `read_recording` for a file still being written: stops at the first undecodable message.
fn read_recording_tolerant(path: &std::path::Path) -> Read {
    let bytes = std::fs::read(path).unwrap_or_default();
    read_messages(re_log_encoding::DecoderApp::decode_lazy(bytes.as_slice()), false)
}

/// A viewer that is gone (nothing listens) or stuck (a socket that takes the
/// connection and never answers) must not hold a shutdown: the file still gets
/// its footer, and closing takes the link's flush timeout, not forever.
#[test]
fn a_viewer_gone_or_stuck_never_holds_up_closing() {
    let stuck = std::net::TcpListener::bind("127.0.0.1:0").expect("binds");
    let gone = std::net::TcpListener::bind("127.0.0.1:0").expect("binds");
    let gone_port = gone.local_addr().expect("addr").port();
    drop(gone);
    for port in [stuck.local_addr().expect("addr").port(), gone_port] {
        let dir = tempfile::tempdir().expect("tempdir");
        let rrd = dir.path().join("both.rrd");
        let cfg = ViewConfig {
            save: Some(rrd.clone()),
            connect: Some(format!("rerun+http://127.0.0.1:{port}/proxy")),
            ..ViewConfig::default()
        };
        let sink = RerunSink::start(&cfg).expect("sink");
        offer_log_lines(&sink, 100_000);
        let began = std::time::Instant::now();
        sink.close();
        let took = began.elapsed();
        // The bound is the documented flush timeout plus slack for a loaded machine.
        assert!(
            took < repoint_view::FLUSH_TIMEOUT * 2 + std::time::Duration::from_secs(5),
            "closing with a viewer at port {port} took {took:?}"
        );
        let r = read_recording(&rrd);
        assert!(
            r.entities.iter().any(|e| e == "site-1/sw-001/log"),
            "the file lost its log"
        );
    }
}

/// Offer `n` log lines of sw-001 to `sink`.
fn offer_log_lines(sink: &RerunSink, n: u64) {
    for i in 0..n {
        sink.event(repoint_twin_core::view::ViewEvent::Log {
            site: SiteId::new("site-1").expect("valid"),
            switch: SwitchId::new("sw-001").expect("valid"),
            t_ns: OFFLINE_EPOCH_NS + i as i64,
            level: "INFO",
            text: format!("event {i}: a line long enough to fill a viewer's queue before long"),
        });
    }
}
