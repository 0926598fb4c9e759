//! Property tests (proptest, shrinking to a smallest case) on every decoder:
//! any bytes are decoded or refused with a reason, never a panic; every valid
//! batch round-trips exactly in both encodings; a valid batch with any one byte
//! changed is refused or still a valid batch for the same key; keys parse or are
//! refused.

use proptest::prelude::*;
use repoint_api::{
    AlarmMessage, BearerNumber, CommandMessage, DriveStatus, Encoding, EventMessage, Key, Sample, SiteId, SwitchId,
    TelemetryBatch, decode_telemetry, encode_telemetry,
};

const T0: i64 = 1_765_000_000_000_000_000;

fn finite(lo: f32, hi: f32) -> impl Strategy<Value = f32> {
    lo..hi
}

fn sample() -> impl Strategy<Value = Sample> {
    (
        (
            finite(-200.0, 200.0),
            finite(-100.0, 100.0),
            finite(-1000.0, 1000.0),
            -1.0e6f64..1.0e6,
            finite(-0.5, 3.6),
        ),
        (finite(-40.0, 150.0), finite(-40.0, 150.0), finite(0.0, 200.0), 0u8..4),
    )
        .prop_map(|((v, i, w, angle, cam), (tm, tg, supply, status))| Sample {
            seq: 0,
            t_ns: 0,
            terminal_voltage_v: v,
            current_a: i,
            motor_speed_rad_s: w,
            motor_angle_rad: angle,
            cam_angle_rad: cam,
            motor_temperature_c: tm,
            gearhead_temperature_c: tg,
            supply_voltage_v: supply,
            drive_status: [
                DriveStatus::Idle,
                DriveStatus::Running,
                DriveStatus::CurrentLimit,
                DriveStatus::Tripped,
            ][usize::from(status)],
        })
}

fn id() -> impl Strategy<Value = String> {
    "[a-z0-9][a-z0-9_-]{0,20}"
}

fn batch() -> impl Strategy<Value = TelemetryBatch> {
    (
        id(),
        id(),
        1u8..=16,
        prop::collection::vec(sample(), 1..40),
        0u64..1 << 40,
        1i64..5_000_000,
    )
        .prop_map(|(site, switch, bearer, mut samples, seq0, dt)| {
            for (k, s) in samples.iter_mut().enumerate() {
                s.seq = seq0 + k as u64;
                s.t_ns = T0 + k as i64 * dt;
            }
            TelemetryBatch {
                version: 1,
                site: SiteId::new(&site).expect("a valid id"),
                switch: SwitchId::new(&switch).expect("a valid id"),
                bearer: BearerNumber::new(bearer).expect("in range"),
                samples,
            }
        })
}

fn key_of(b: &TelemetryBatch) -> String {
    repoint_api::keys::telemetry(&b.site, &b.switch, b.bearer)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn any_bytes_are_decoded_or_refused_never_a_panic(bytes in prop::collection::vec(any::<u8>(), 0..2048)) {
        for enc in [Encoding::Binary, Encoding::Json] {
            let _ = decode_telemetry(&bytes, enc, None);
            let _ = decode_telemetry(&bytes, enc, Some("repoint/s/w/bearer/1/telemetry"));
        }
        let _ = EventMessage::decode(&bytes, Some("repoint/s/w/events"));
        let _ = EventMessage::decode(&bytes, None);
        let _ = CommandMessage::decode(&bytes);
        let _ = AlarmMessage::decode(&bytes);
    }

    #[test]
    fn any_text_as_json_is_decoded_or_refused(text in "\\PC{0,400}") {
        let _ = decode_telemetry(text.as_bytes(), Encoding::Json, None);
        let _ = EventMessage::decode(text.as_bytes(), None);
        let _ = CommandMessage::decode(text.as_bytes());
    }

    #[test]
    fn every_valid_batch_round_trips_exactly(b in batch()) {
        let key = key_of(&b);
        for enc in [Encoding::Binary, Encoding::Json] {
            let back = decode_telemetry(&encode_telemetry(&b, enc).expect("encodes"), enc, Some(&key));
            prop_assert_eq!(back.as_ref(), Ok(&b), "{:?}", enc);
        }
    }

    #[test]
    fn one_changed_byte_is_refused_or_still_the_same_switch(b in batch(), at in any::<prop::sample::Index>(), to in any::<u8>()) {
        let key = key_of(&b);
        for enc in [Encoding::Binary, Encoding::Json] {
            let mut bytes = encode_telemetry(&b, enc).expect("encodes");
            let i = at.index(bytes.len());
            bytes[i] = to;
            if let Ok(d) = decode_telemetry(&bytes, enc, Some(&key)) {
                // Whatever is accepted is valid and for the key it came on.
                prop_assert_eq!((&d.site, &d.switch, d.bearer), (&b.site, &b.switch, b.bearer));
                prop_assert!(d.samples.windows(2).all(|w| w[0].t_ns < w[1].t_ns));
                prop_assert!(d.samples.iter().all(|s| s.current_a.is_finite() && s.cam_angle_rad.is_finite()));
            }
        }
    }

    #[test]
    fn any_key_parses_or_is_refused(key in "(repoint|x)?(/[a-z0-9+@*_-]{0,6}){0,7}") {
        if let Ok(k) = Key::parse(&key) {
            // A key that parses names valid ids.
            let (site, switch) = match &k {
                Key::Telemetry { site, switch, .. }
                | Key::Events { site, switch }
                | Key::Command { site, switch }
                | Key::Alarms { site, switch } => (site.clone(), switch.clone()),
            };
            prop_assert!(SiteId::new(&site).is_ok());
            prop_assert!(SwitchId::new(&switch).is_ok());
        }
    }
}
