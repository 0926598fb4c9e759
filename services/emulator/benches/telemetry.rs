//! Telemetry throughput over Zenoh on loopback, against raw Zenoh in the same run,
//! and how many switches the emulator runs in real time on one core.
//!
//! `cargo bench -p repoint-emulator --bench telemetry`. Every loop is bounded in
//! count and time.

use std::time::{Duration, Instant};

use repoint_api::{Encoding, decode_telemetry, encode_telemetry};
use repoint_bus::{BusConfig, Recovery, decode, telemetry_publisher, telemetry_subscriber};
use repoint_emulator::fleet::{FleetConfig, OFFLINE_EPOCH_NS};
use repoint_emulator::{Scenario, run_offline};

const BATCHES: usize = 20_000;

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .expect("bind")
        .local_addr()
        .expect("addr")
        .port()
}

/// Batches from the emulator, so payloads are realistic.
fn sample_batches(n: usize) -> Vec<repoint_api::TelemetryBatch> {
    let cfg = FleetConfig {
        switches: 1,
        ..FleetConfig::default()
    };
    let mut fleet = cfg.build(&Scenario::default(), OFFLINE_EPOCH_NS).expect("fleet");
    let mut out = Vec::with_capacity(n);
    let seconds = (n as f64 / 300.0).ceil() + 1.0;
    run_offline(
        &mut fleet,
        seconds,
        cfg.rate_hz,
        |b| {
            if out.len() < n {
                out.push(b.clone())
            }
        },
        |_| {},
    )
    .expect("runs");
    // One key per message stream: keep bearer 1 only, renumbered in order.
    out.retain(|b| b.bearer == 1);
    out
}

/// End-to-end samples per second over loopback. `contract`: encode each batch,
/// publish through the advanced publisher, receive through the advanced
/// subscriber and decode (the telemetry path). Otherwise: pre-encoded bytes through
/// a plain publisher and subscriber (raw Zenoh). Both block on congestion, so the
/// figure is what the receiver sustains without drops.
async fn pubsub(batches: &[repoint_api::TelemetryBatch], enc: Encoding, contract: bool) -> f64 {
    use zenoh::qos::CongestionControl;
    let per = batches[0].samples.len();
    let payloads: Vec<Vec<u8>> = batches
        .iter()
        .map(|b| encode_telemetry(b, enc).expect("encodes"))
        .collect();
    let port = free_port();
    let a = repoint_bus::open(&BusConfig::listen_on(port)).await.expect("session");
    let b = repoint_bus::open(&BusConfig::connect_to(port)).await.expect("session");
    let key = "repoint/site-1/sw-001/bearer/1/telemetry".to_string();
    let (tx, mut rx) = tokio::sync::mpsc::channel::<usize>(1);
    let consumer: tokio::task::JoinHandle<(usize, Instant)> = if contract {
        let sub = telemetry_subscriber(&b, &key, Recovery::FromCache).await.expect("sub");
        tokio::spawn(async move {
            let _ = tx.send(0).await;
            let (mut n, mut last) = (0usize, Instant::now());
            while n < BATCHES {
                match tokio::time::timeout(Duration::from_secs(2), sub.recv_async()).await {
                    Ok(Ok(s)) => {
                        std::hint::black_box(decode(&s).expect("valid"));
                        n += 1;
                        last = Instant::now();
                    }
                    _ => break,
                }
            }
            (n, last)
        })
    } else {
        let sub = b.declare_subscriber(key.clone()).await.expect("sub");
        tokio::spawn(async move {
            let _ = tx.send(0).await;
            let (mut n, mut last) = (0usize, Instant::now());
            while n < BATCHES {
                match tokio::time::timeout(Duration::from_secs(2), sub.recv_async()).await {
                    Ok(Ok(s)) => {
                        std::hint::black_box(s.payload().len());
                        n += 1;
                        last = Instant::now();
                    }
                    _ => break,
                }
            }
            (n, last)
        })
    };
    let _ = rx.recv().await;
    let began;
    if contract {
        let p = telemetry_publisher(&a, key, enc, CongestionControl::Block)
            .await
            .expect("pub");
        wait_matched(|| async { p.matching_status().await.map(|m| m.matching()).unwrap_or(false) }).await;
        began = Instant::now();
        for batch in batches.iter().cycle().take(BATCHES) {
            p.put(encode_telemetry(batch, enc).expect("encodes"))
                .await
                .expect("put");
        }
    } else {
        let p = a
            .declare_publisher(key)
            .congestion_control(CongestionControl::Block)
            .await
            .expect("pub");
        wait_matched(|| async { p.matching_status().await.map(|m| m.matching()).unwrap_or(false) }).await;
        began = Instant::now();
        for payload in payloads.iter().cycle().take(BATCHES) {
            p.put(payload.clone()).await.expect("put");
        }
    }
    let (received, last) = consumer.await.expect("consumer");
    assert!(received == BATCHES, "only {received} of {BATCHES} arrived");
    let _ = a.close().await;
    let _ = b.close().await;
    received as f64 * per as f64 / last.duration_since(began).as_secs_f64()
}

async fn wait_matched<F, Fut>(matched: F)
where
    F: Fn() -> Fut,
    Fut: std::future::Future<Output = bool>,
{
    for _ in 0..100 {
        if matched().await {
            return;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    panic!("no subscriber matched within 5 s");
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    // `cargo bench` passes --bench; `cargo test --all-targets` runs this binary
    // without it, where a smoke check of one small run is enough.
    if std::env::args().any(|a| a == "--list") {
        println!("telemetry: bench");
        return;
    }
    if !std::env::args().any(|a| a == "--bench") {
        let batches = sample_batches(50);
        assert!(!batches.is_empty());
        return;
    }
    let batches = sample_batches(500);
    let per = batches[0].samples.len();
    println!(
        "| encoding | batch bytes | encode samples/s | decode samples/s | encode, publish, receive, decode samples/s | raw Zenoh, same bytes, samples/s | ratio |"
    );
    println!("|---|---|---|---|---|---|---|");
    for enc in [Encoding::Json, Encoding::Binary] {
        let payloads: Vec<Vec<u8>> = batches
            .iter()
            .map(|b| encode_telemetry(b, enc).expect("encodes"))
            .collect();
        let bytes = payloads.iter().map(Vec::len).sum::<usize>() / payloads.len();
        let key = "repoint/site-1/sw-001/bearer/1/telemetry".to_string();
        let t = Instant::now();
        let mut n = 0;
        while n < 200_000 && t.elapsed() < Duration::from_secs(2) {
            std::hint::black_box(encode_telemetry(&batches[n % batches.len()], enc).expect("encodes"));
            n += 1;
        }
        let enc_rate = n as f64 * per as f64 / t.elapsed().as_secs_f64();
        let t = Instant::now();
        let mut n = 0;
        while n < 200_000 && t.elapsed() < Duration::from_secs(2) {
            std::hint::black_box(decode_telemetry(&payloads[n % payloads.len()], enc, Some(&key)).expect("valid"));
            n += 1;
        }
        let dec_rate = n as f64 * per as f64 / t.elapsed().as_secs_f64();
        let full = pubsub(&batches, enc, true).await;
        let raw = pubsub(&batches, enc, false).await;
        println!(
            "| {enc:?} | {bytes} | {enc_rate:.0} | {dec_rate:.0} | {full:.0} | {raw:.0} | {:.2} |",
            full / raw
        );
    }
    // Emulator capacity: switch-seconds emulated per wall second, encoding included.
    let cfg = FleetConfig {
        switches: 20,
        ..FleetConfig::default()
    };
    let mut fleet = cfg.build(&Scenario::default(), OFFLINE_EPOCH_NS).expect("fleet");
    let seconds = 10.0;
    let t = Instant::now();
    let mut bytes = 0usize;
    run_offline(
        &mut fleet,
        seconds,
        cfg.rate_hz,
        |b| bytes += encode_telemetry(b, Encoding::Binary).expect("encodes").len(),
        |_| {},
    )
    .expect("runs");
    let wall = t.elapsed().as_secs_f64();
    println!(
        "\nemulator: {} switches x {seconds} s at 1 kHz in {wall:.2} s on one thread: {:.0} switches in real time on one core ({bytes} bytes encoded)",
        cfg.switches,
        cfg.switches as f64 * seconds / wall
    );
}
