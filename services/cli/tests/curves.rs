//! `repoint curves`: a throw stored by a twin, shown against its reference in a
//! Rerun recording that is read back; a throw that does not exist is refused
//! with the argument named.

use std::collections::BTreeMap;
use std::process::Command;

use re_sdk::log::{Chunk, LogMsg};
use repoint_emulator::Scenario;
use repoint_emulator::fleet::{FleetConfig, OFFLINE_EPOCH_NS, run_offline};
use repoint_twin::store::Store;
use repoint_twin_core::{Twin, TwinConfig, TwinOutput};

/// A database with one switch's throws, the first two learnt as its baseline.
async fn database(path: &std::path::Path) -> Store {
    let fleet = FleetConfig {
        switches: 1,
        throw_interval_s: 4.0,
        ..FleetConfig::default()
    };
    let mut em = fleet.build(&Scenario::default(), OFFLINE_EPOCH_NS).expect("fleet");
    let mut batches = Vec::new();
    run_offline(&mut em, 17.0, fleet.rate_hz, |b| batches.push(b.clone()), |_| {}).expect("runs");
    let sw = repoint_plant::presets::preset(&fleet.preset).expect("preset").clone();
    let mut cfg = TwinConfig::default();
    cfg.health.baseline_skip = 0;
    cfg.health.baseline_throws = 2;
    let mut twin = Twin::new(&"site-1/sw-001".parse().expect("valid"), 1, sw, &cfg).expect("twin");
    let mut out = TwinOutput::default();
    for b in &batches {
        twin.ingest(b, &mut out).expect("its bearers");
    }
    twin.flush(&mut out);
    let store = Store::open(path, None).await.expect("opens");
    store.switch_key("site-1", "sw-001").await.expect("key");
    for r in &out.recordings {
        store.insert_recording(r).await.expect("throw stored");
    }
    store
}

/// Every scalar series in a recording on `timeline`, by entity path.
fn read_series(path: &std::path::Path, timeline: &'static str) -> BTreeMap<String, Vec<(i64, f64)>> {
    let file = std::io::BufReader::new(std::fs::File::open(path).expect("recording exists"));
    let scalars = re_sdk_types::archetypes::Scalars::descriptor_scalars().component;
    let mut series = BTreeMap::<String, Vec<(i64, f64)>>::new();
    for msg in re_log_encoding::DecoderApp::decode_lazy(file) {
        let LogMsg::ArrowMsg(_, arrow) = msg.expect("decodes") else {
            continue;
        };
        let chunk = Chunk::from_arrow_msg(&arrow).expect("a chunk");
        let Some(times) = chunk.timelines().get(&timeline.into()) else {
            continue;
        };
        let path = chunk.entity_path().to_string().trim_start_matches('/').to_string();
        for (t, v) in times.times_raw().iter().zip(chunk.iter_slices::<f64>(scalars)) {
            if let Some(v) = v.first() {
                series.entry(path.clone()).or_default().push((*t, *v));
            }
        }
    }
    series
}

/// A folder, the database's path in it, and a runtime to fill it.
fn scratch() -> (tempfile::TempDir, std::path::PathBuf, tokio::runtime::Runtime) {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join("t.sqlite");
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("rt");
    (dir, db, rt)
}

#[test]
fn a_throw_against_its_reference_reads_back_from_the_recording() {
    let (dir, db, rt) = scratch();
    let store = rt.block_on(database(&db));
    let throws = rt.block_on(store.throws("site-1", "sw-001", 100)).expect("throws");
    let last = throws
        .iter()
        .find(|t| !t.reference && t.locked && t.recorded)
        .expect("a throw after the baseline");
    let first = throws.iter().find(|t| t.reference).expect("a reference throw");
    let (id, cmp) = (last.id.expect("id"), first.id.expect("id"));
    let curves = rt
        .block_on(repoint_twin::curves::load(
            &store,
            &"site-1/sw-001".parse().expect("valid"),
            id,
            Some(cmp),
        ))
        .expect("curves");
    assert!(curves.reference_missing.is_none(), "{:?}", curves.reference_missing);
    rt.block_on(store.close());

    let rrd = dir.path().join("curves.rrd");
    let out = Command::new(env!("CARGO_BIN_EXE_repoint"))
        .args(["curves", "--database"])
        .arg(&db)
        .args([
            "site-1/sw-001",
            &id.to_string(),
            "--compare",
            &cmp.to_string(),
            "--rerun-save",
        ])
        .arg(&rrd)
        .output()
        .expect("runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("bins outside the band"), "{stdout}");
    // The recording brings its layout, made active.
    let file = std::io::BufReader::new(std::fs::File::open(&rrd).expect("recording exists"));
    let activated = re_log_encoding::DecoderApp::decode_lazy(file)
        .any(|m| matches!(m, Ok(LogMsg::BlueprintActivationCommand(c)) if c.make_active));
    assert!(activated, "no active blueprint in the curves recording");

    // Against cam angle: every quantity's throw, reference, band, deviation and
    // compared throw, bin for bin as the curves have them (degrees on the timeline).
    let by_angle = read_series(&rrd, repoint_view::curves::ANGLE_TIMELINE);
    for b in &curves.bearers {
        for q in &b.by_cam_angle {
            let root = format!(
                "site-1/sw-001/throw/{id}/bearer/{}/by_cam_angle/{}",
                b.bearer, q.quantity
            );
            for (leaf, values) in [
                ("this", Some(&q.value)),
                ("reference", q.reference.as_ref()),
                ("band_low", q.reference_lo.as_ref()),
                ("band_high", q.reference_hi.as_ref()),
                ("deviation", q.deviation.as_ref()),
                ("compare", q.compare.as_ref()),
            ] {
                let values = values.expect("drawn");
                let want: Vec<(i64, f64)> = b
                    .cam_angle_rad
                    .iter()
                    .zip(values)
                    .filter_map(|(x, v)| v.map(|v| (x.to_degrees().round() as i64, v)))
                    .collect();
                assert!(want.len() > 45, "{root}/{leaf}: {} bins", want.len());
                assert_eq!(by_angle.get(&format!("{root}/{leaf}")), Some(&want), "{root}/{leaf}");
            }
        }
    }
    // Against time: every series of every bearer, at full rate, on its own times.
    let by_time = read_series(&rrd, repoint_view::curves::THROW_TIMELINE);
    for b in &curves.bearers {
        for s in &b.by_time {
            let path = format!("site-1/sw-001/throw/{id}/bearer/{}/by_time/{}", b.bearer, s.quantity);
            let want: Vec<(i64, f64)> = b
                .time_s
                .iter()
                .zip(&s.values)
                .filter_map(|(t, v)| v.map(|v| ((t * 1e9).round() as i64, v)))
                .collect();
            assert!(want.len() > 2000, "{path}: {} samples", want.len());
            assert_eq!(by_time.get(&path), Some(&want), "{path}");
        }
    }
    // The reference is the reference throw's own curve (one a direction here).
    assert_eq!(curves.reference_throws.len(), 1, "{:?}", curves.reference_throws);
    let store = rt.block_on(Store::open_read_only(&db)).expect("opens");
    let own = rt
        .block_on(repoint_twin::curves::load(
            &store,
            &"site-1/sw-001".parse().expect("valid"),
            curves.reference_throws[0],
            None,
        ))
        .expect("its curves");
    for (b, r) in curves.bearers.iter().zip(&own.bearers) {
        assert_eq!(b.by_cam_angle[0].reference.as_ref(), Some(&r.by_cam_angle[0].value));
    }
}

#[test]
fn a_throw_that_is_not_stored_is_refused_naming_it() {
    let (dir, db, rt) = scratch();
    rt.block_on(async {
        let store = Store::open(&db, None).await.expect("opens");
        store.switch_key("site-1", "sw-001").await.expect("key");
        store.close().await;
    });
    // The command's error output, after it failed.
    let refused = |switch: &str| {
        let out = Command::new(env!("CARGO_BIN_EXE_repoint"))
            .args(["curves", "--database"])
            .arg(&db)
            .args([switch, "42", "--rerun-save"])
            .arg(dir.path().join("x.rrd"))
            .output()
            .expect("runs");
        assert!(!out.status.success());
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let stderr = refused("site-1/sw-001");
    assert!(
        stderr.contains("THROW 42") && stderr.contains("no throw 42"),
        "{stderr}"
    );
    let stderr = refused("site-1/sw-999");
    assert!(stderr.contains("SWITCH `site-1/sw-999`"), "{stderr}");
}
