//! Encode and decode (with validation) throughput of a 10-sample batch, both encodings.

use repoint_api::{BearerNumber, SiteId, SwitchId};
use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use repoint_api::{DriveStatus, Encoding, Sample, TelemetryBatch, decode_telemetry, encode_telemetry};

fn batch() -> TelemetryBatch {
    TelemetryBatch {
        version: 1,
        site: SiteId::new("site-1").expect("valid"),
        switch: SwitchId::new("sw-001").expect("valid"),
        bearer: BearerNumber::new(1).expect("valid"),
        samples: (0..10)
            .map(|k| Sample {
                seq: 100 + k,
                t_ns: 1_767_225_600_000_000_000 + k as i64 * 1_000_000,
                terminal_voltage_v: 61.25,
                current_a: 17.5 + k as f32 * 0.01,
                motor_speed_rad_s: 143.2,
                motor_angle_rad: 4012.7,
                cam_angle_rad: 1.52,
                motor_temperature_c: 24.1,
                gearhead_temperature_c: 21.3,
                supply_voltage_v: 109.9,
                drive_status: DriveStatus::Running,
            })
            .collect(),
    }
}

fn codec(c: &mut Criterion) {
    let b = batch();
    let key = "repoint/site-1/sw-001/bearer/1/telemetry";
    let mut g = c.benchmark_group("codec");
    g.throughput(Throughput::Elements(b.samples.len() as u64));
    for (name, enc) in [("json", Encoding::Json), ("binary", Encoding::Binary)] {
        let bytes = encode_telemetry(&b, enc).expect("encodes");
        g.bench_function(format!("encode_{name}"), |x| {
            x.iter(|| black_box(encode_telemetry(black_box(&b), enc).expect("encodes")))
        });
        g.bench_function(format!("decode_{name}"), |x| {
            x.iter(|| black_box(decode_telemetry(black_box(&bytes), enc, Some(key)).expect("valid")))
        });
    }
    g.finish();
}

criterion_group!(benches, codec);
criterion_main!(benches);
