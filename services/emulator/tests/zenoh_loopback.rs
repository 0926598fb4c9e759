//! Telemetry over real Zenoh sessions on loopback: both encodings, late joiners,
//! gap recovery, malformed payloads, record and replay.

use repoint_api::{BearerNumber, SiteId, SwitchId};
use std::collections::BTreeSet;
use std::time::Duration;

use repoint_api::{DriveStatus, Encoding, Reason, Sample, TelemetryBatch, encode_telemetry, keys};
use repoint_bus::CongestionControl;
use repoint_bus::{BusConfig, Recovery, decode, telemetry_publisher, telemetry_subscriber};
use repoint_emulator::fleet::{EncodingName, FleetConfig};
use repoint_emulator::{Scenario, record};
use zenoh::Wait;

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .expect("bind")
        .local_addr()
        .expect("addr")
        .port()
}

fn batch(bearer: u8, first_seq: u64, n: usize) -> TelemetryBatch {
    TelemetryBatch {
        version: 1,
        site: SiteId::new("lab").expect("valid"),
        switch: SwitchId::new("sw-001").expect("valid"),
        bearer: BearerNumber::new(bearer).expect("valid"),
        samples: (0..n as u64)
            .map(|k| Sample {
                seq: first_seq + k,
                t_ns: 1_767_225_600_000_000_000 + ((first_seq + k) * 1_000_000) as i64,
                terminal_voltage_v: 12.5,
                current_a: 3.0 + k as f32,
                motor_speed_rad_s: 50.0,
                motor_angle_rad: 1.0,
                cam_angle_rad: 0.5,
                motor_temperature_c: 30.0,
                gearhead_temperature_c: 25.0,
                supply_voltage_v: 110.0,
                drive_status: DriveStatus::Running,
            })
            .collect(),
    }
}

async fn recv(
    sub: &zenoh_ext::AdvancedSubscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
) -> zenoh::sample::Sample {
    tokio::time::timeout(Duration::from_secs(10), sub.recv_async())
        .await
        .expect("a sample within 10 s")
        .expect("open")
}

/// Wait until the publisher sees a matching subscriber (links come up after `open`).
async fn wait_matched(p: &zenoh_ext::AdvancedPublisher<'_>) {
    for _ in 0..100 {
        if p.matching_status().await.map(|m| m.matching()).unwrap_or(false) {
            return;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    panic!("no subscriber matched within 5 s");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn round_trip_in_both_encodings() {
    let port = free_port();
    let a = repoint_bus::open(&BusConfig::listen_on(port))
        .await
        .expect("publisher session");
    let b = repoint_bus::open(&BusConfig::connect_to(port))
        .await
        .expect("subscriber session");
    let sub = telemetry_subscriber(&b, keys::ALL_TELEMETRY, Recovery::FromCache)
        .await
        .expect("sub");
    for (bearer, enc) in [(1u8, Encoding::Json), (2, Encoding::Binary)] {
        let key = format!("repoint/lab/sw-001/bearer/{}/telemetry", bearer);
        let p = telemetry_publisher(&a, key, enc, CongestionControl::Drop)
            .await
            .expect("pub");
        wait_matched(&p).await;
        let sent = batch(bearer, 1, 10);
        p.put(encode_telemetry(&sent, enc).expect("encodes"))
            .await
            .expect("put");
        let got = recv(&sub).await;
        assert_eq!(got.encoding().to_string(), enc.as_str());
        assert_eq!(decode(&got).expect("valid"), sent, "{enc:?}");
    }
    a.close().await.expect("close");
    b.close().await.expect("close");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_late_joiner_gets_the_publishers_cache() {
    let port = free_port();
    let a = repoint_bus::open(&BusConfig::listen_on(port)).await.expect("session");
    let p = telemetry_publisher(
        &a,
        "repoint/lab/sw-001/bearer/1/telemetry".to_string(),
        Encoding::Binary,
        CongestionControl::Drop,
    )
    .await
    .expect("pub");
    for k in 0..20u64 {
        p.put(encode_telemetry(&batch(1, 1 + 10 * k, 10), Encoding::Binary).expect("encodes"))
            .await
            .expect("put");
    }
    // Joins after all twenty were published.
    let b = repoint_bus::open(&BusConfig::connect_to(port)).await.expect("session");
    let sub = telemetry_subscriber(&b, keys::ALL_TELEMETRY, Recovery::FromCache)
        .await
        .expect("sub");
    let mut seqs = Vec::new();
    for _ in 0..20 {
        seqs.push(decode(&recv(&sub).await).expect("valid").samples[0].seq);
    }
    assert_eq!(seqs, (0..20u64).map(|k| 1 + 10 * k).collect::<Vec<_>>());
    a.close().await.expect("close");
    b.close().await.expect("close");
}

fn router_config(port: u16) -> zenoh::Config {
    let mut c = zenoh::Config::default();
    for (k, v) in [
        ("mode", "\"router\"".to_string()),
        ("scouting/multicast/enabled", "false".into()),
        ("listen/endpoints", format!("[\"tcp/127.0.0.1:{port}\"]")),
        ("timestamping/enabled", "true".into()),
    ] {
        c.insert_json5(k, &v).expect("config");
    }
    c
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_subscriber_that_misses_samples_recovers_them_from_the_cache() {
    let port = free_port();
    let client = |port| BusConfig {
        mode: "client".into(),
        listen: vec![],
        connect: vec![format!("tcp/127.0.0.1:{port}")],
        ..BusConfig::default()
    };
    let router = zenoh::open(router_config(port)).await.expect("router");
    let a = repoint_bus::open(&client(port)).await.expect("publisher");
    let b = repoint_bus::open(&client(port)).await.expect("subscriber");
    let sub = telemetry_subscriber(&b, keys::ALL_TELEMETRY, Recovery::FromCache)
        .await
        .expect("sub");
    let p = telemetry_publisher(
        &a,
        "repoint/lab/sw-001/bearer/1/telemetry".to_string(),
        Encoding::Binary,
        CongestionControl::Drop,
    )
    .await
    .expect("pub");
    wait_matched(&p).await;
    p.put(encode_telemetry(&batch(1, 1, 10), Encoding::Binary).expect("encodes"))
        .await
        .expect("put");
    assert_eq!(decode(&recv(&sub).await).expect("valid").samples[0].seq, 1);
    // The network goes away; three batches are published into the void.
    router.close().await.expect("close router");
    tokio::time::sleep(Duration::from_millis(500)).await;
    for k in 1..4u64 {
        p.put(encode_telemetry(&batch(1, 1 + 10 * k, 10), Encoding::Binary).expect("encodes"))
            .await
            .expect("put");
    }
    // It comes back; the subscriber notices the gap (heartbeat or next sample) and
    // fetches the missed batches from the publisher's cache, in order.
    let router = zenoh::open(router_config(port)).await.expect("router again");
    tokio::time::sleep(Duration::from_secs(8)).await; // clients reconnect
    p.put(encode_telemetry(&batch(1, 41, 10), Encoding::Binary).expect("encodes"))
        .await
        .expect("put");
    let mut seqs = Vec::new();
    for _ in 0..4 {
        seqs.push(decode(&recv(&sub).await).expect("valid").samples[0].seq);
    }
    assert_eq!(seqs, vec![11, 21, 31, 41]);
    a.close().await.expect("close");
    b.close().await.expect("close");
    router.close().await.expect("close");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn malformed_payloads_are_rejected_with_the_right_reason() {
    let port = free_port();
    let a = repoint_bus::open(&BusConfig::listen_on(port)).await.expect("session");
    let b = repoint_bus::open(&BusConfig::connect_to(port)).await.expect("session");
    let sub = telemetry_subscriber(&b, keys::ALL_TELEMETRY, Recovery::FromCache)
        .await
        .expect("sub");
    let key1 = "repoint/lab/sw-001/bearer/1/telemetry".to_string();
    let p = a.declare_publisher(key1.clone()).await.expect("plain publisher");
    for _ in 0..100 {
        if p.matching_status().await.map(|m| m.matching()).unwrap_or(false) {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let bin = encode_telemetry(&batch(1, 1, 10), Encoding::Binary).expect("encodes");
    let json = String::from_utf8(encode_telemetry(&batch(1, 1, 3), Encoding::Json).expect("encodes")).expect("utf8");
    let cases: Vec<(Vec<u8>, &str, Reason)> = vec![
        (
            bin[..bin.len() - 10].to_vec(),
            repoint_api::BINARY_ENCODING,
            Reason::Truncated,
        ),
        (
            json.replace("\"current_a\":3.0", "\"current_a\":true").into_bytes(),
            repoint_api::JSON_ENCODING,
            Reason::Malformed,
        ),
        (
            encode_telemetry(&batch(2, 1, 3), Encoding::Binary).expect("encodes"),
            repoint_api::BINARY_ENCODING,
            Reason::MalformedKey,
        ),
        (bin.clone(), "text/plain", Reason::UnknownEncoding),
        (bin.clone(), repoint_api::BINARY_ENCODING, Reason::Malformed), // sentinel: must decode fine
    ];
    for (payload, enc, _) in &cases {
        p.put(payload.clone())
            .encoding(zenoh::bytes::Encoding::from(*enc))
            .await
            .expect("put");
    }
    for (i, (_, _, reason)) in cases.iter().enumerate() {
        let got = decode(&recv(&sub).await);
        if i == cases.len() - 1 {
            assert!(got.is_ok(), "good telemetry after bad must still decode: {got:?}");
        } else {
            assert_eq!(got.expect_err("must be refused").reason, *reason, "case {i}");
        }
    }
    a.close().await.expect("close");
    b.close().await.expect("close");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn record_then_replay_reproduces_the_samples() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("rec.mcap");
    let emu_port = free_port();
    let cfg = FleetConfig {
        switches: 1,
        throw_interval_s: 1.0,
        encoding: EncodingName::Binary,
        ..FleetConfig::default()
    };
    let scenario = Scenario::default();
    let (emu_bus, rec_bus) = (BusConfig::listen_on(emu_port), BusConfig::connect_to(emu_port));
    let emulate = repoint_emulator::run_online(
        &cfg,
        &scenario,
        &emu_bus,
        Some(Duration::from_secs(3)),
        std::future::pending(),
    );
    let rec = async {
        tokio::time::sleep(Duration::from_millis(300)).await; // the emulator's listener first
        record::record(
            &rec_bus,
            &path,
            &record::RecordOptions {
                keys: vec![keys::ALL_TELEMETRY.into()],
                duration: Some(Duration::from_millis(2500)),
                ..record::RecordOptions::everything()
            },
            std::future::pending(),
        )
        .await
    };
    let (stats, rec_stats) = tokio::join!(emulate, rec);
    let stats = stats.expect("emulator ran");
    let rec_stats = rec_stats.expect("recorded");
    assert!(stats.batches >= 600, "{stats:?}");
    assert!(rec_stats.messages >= 300, "{rec_stats:?}");
    let recorded = record::read(&path).expect("readable MCAP");
    assert_eq!(recorded.len() as u64, rec_stats.messages);
    let want: BTreeSet<(String, u64)> = recorded
        .iter()
        .map(|r| {
            let enc = Encoding::parse(&r.encoding).expect("encoding");
            let b = repoint_api::decode_telemetry(&r.payload, enc, Some(&r.key)).expect("valid");
            (r.key.clone(), b.samples[0].seq)
        })
        .collect();

    // Replay to a fresh subscriber, four times faster.
    let port = free_port();
    let listener = repoint_bus::open(&BusConfig::listen_on(port)).await.expect("session");
    let sub = listener
        .declare_subscriber(keys::ALL_TELEMETRY)
        .with(zenoh::handlers::FifoChannel::new(100_000))
        .await
        .expect("sub");
    let replay = record::replay(
        &BusConfig::connect_to(port),
        &path,
        Some(4.0),
        false,
        Duration::from_millis(800),
    )
    .await
    .expect("replayed");
    assert_eq!(replay.messages, recorded.len() as u64);
    let mut got = BTreeSet::new();
    let mut payloads_match = true;
    while let Ok(Some(s)) = sub.try_recv() {
        let b = decode(&s).expect("replayed telemetry decodes");
        let key = s.key_expr().as_str().to_string();
        let original = recorded.iter().find(|r| {
            r.key == key && {
                let enc = Encoding::parse(&r.encoding).expect("enc");
                repoint_api::decode_telemetry(&r.payload, enc, Some(&r.key)).map(|x| x.samples[0].seq)
                    == Ok(b.samples[0].seq)
            }
        });
        payloads_match &= original.is_some_and(|o| o.payload == s.payload().to_bytes().as_ref());
        got.insert((key, b.samples[0].seq));
    }
    assert_eq!(got, want, "replay must reproduce every recorded batch");
    assert!(payloads_match, "replayed payloads must be byte-identical");
    // Original timing at 4x: ~2.5 s of recording in well under 2.5 s but not instantly.
    assert!(replay.seconds > 0.3 && replay.seconds < 2.0, "{replay:?}");
    let _ = listener.close().wait();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_command_message_throws_the_switch() {
    let port = free_port();
    let cfg = FleetConfig {
        switches: 1,
        throw_interval_s: 1000.0,
        ..FleetConfig::default()
    };
    let scenario = Scenario::default();
    let emu_bus = BusConfig::listen_on(port);
    let emulate = repoint_emulator::run_online(
        &cfg,
        &scenario,
        &emu_bus,
        Some(Duration::from_secs(6)),
        std::future::pending(),
    );
    let client = async {
        tokio::time::sleep(Duration::from_millis(300)).await;
        let s = repoint_bus::open(&BusConfig::connect_to(port)).await.expect("session");
        let events = s
            .declare_subscriber("repoint/site-1/sw-001/events".to_string())
            .await
            .expect("sub");
        tokio::time::sleep(Duration::from_millis(700)).await;
        let cmd = repoint_api::CommandMessage {
            version: 1,
            request_id: "r-1".into(),
            throw_to: repoint_api::Position::Normal,
        };
        s.put(
            "repoint/site-1/sw-001/command".to_string(),
            serde_json::to_vec(&cmd).expect("json"),
        )
        .await
        .expect("put");
        s.put("repoint/site-1/sw-001/command".to_string(), b"{not json".to_vec())
            .await
            .expect("put");
        let deadline = tokio::time::Instant::now() + Duration::from_secs(5);
        while tokio::time::Instant::now() < deadline {
            if let Ok(Ok(sample)) = tokio::time::timeout(Duration::from_millis(200), events.recv_async()).await {
                let ev =
                    repoint_api::EventMessage::decode(&sample.payload().to_bytes(), Some(sample.key_expr().as_str()))
                        .expect("valid event");
                if let repoint_api::Event::ThrowCommanded {
                    to,
                    request_id: Some(id),
                } = ev.event
                {
                    let _ = s.close().await;
                    return Some((to, id));
                }
            }
        }
        None
    };
    let (stats, got) = tokio::join!(emulate, client);
    let stats = stats.expect("ran");
    assert_eq!(got, Some((repoint_api::Position::Normal, "r-1".to_string())));
    assert_eq!((stats.commands, stats.rejected_commands), (1, 1), "{stats:?}");
}

/// Recording a bus where nobody publishes is an error naming the keys, and
/// leaves no file behind (an empty recording looked like a result).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn recording_nothing_fails_loudly_and_leaves_no_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("nothing.mcap");
    let port = free_port();
    // Somebody to connect to, who publishes nothing.
    let _quiet = repoint_bus::open(&BusConfig::listen_on(port)).await.expect("session");
    let r = record::record(
        &BusConfig::connect_to(port),
        &path,
        &record::RecordOptions {
            heard_within: Some(Duration::from_millis(800)),
            ..record::RecordOptions::everything()
        },
        std::future::pending(),
    )
    .await;
    let e = r.expect_err("nothing heard must fail").to_string();
    assert!(e.contains("nothing heard") && e.contains(keys::ALL_EVENTS), "{e}");
    assert!(!path.exists(), "an empty recording was left behind");
}
