//! Round trips in both encodings, and each kind of bad input refused with its reason.

use repoint_api::codec::{SAMPLE_BYTES, encode_telemetry};
use repoint_api::{
    BearerNumber, DriveStatus, Encoding, Key, Reason, Sample, SiteId, SwitchId, TelemetryBatch, decode_telemetry, keys,
};

fn batch(n: usize) -> TelemetryBatch {
    let samples = (0..n)
        .map(|k| Sample {
            seq: 1000 + k as u64,
            t_ns: 1_765_000_000_000_000_000 + k as i64 * 1_000_000,
            terminal_voltage_v: 42.5 + k as f32 * 0.1,
            current_a: -3.25 + k as f32,
            motor_speed_rad_s: 120.0,
            motor_angle_rad: 12_345.678_9 + k as f64,
            cam_angle_rad: 1.234_5,
            motor_temperature_c: 31.5,
            gearhead_temperature_c: 25.25,
            supply_voltage_v: 109.8,
            drive_status: if k % 2 == 0 {
                DriveStatus::Running
            } else {
                DriveStatus::CurrentLimit
            },
        })
        .collect();
    TelemetryBatch {
        version: 1,
        site: SiteId::new("loughborough").expect("valid"),
        switch: SwitchId::new("sw-101").expect("valid"),
        bearer: BearerNumber::new(3).expect("valid"),
        samples,
    }
}

const KEY: &str = "repoint/loughborough/sw-101/bearer/3/telemetry";

#[test]
fn both_encodings_round_trip_exactly() {
    for enc in [Encoding::Json, Encoding::Binary] {
        for n in [1, 10, 1000] {
            let b = batch(n);
            let bytes = encode_telemetry(&b, enc).expect("encodes");
            let back = decode_telemetry(&bytes, enc, Some(KEY)).unwrap_or_else(|e| panic!("{enc:?} {n}: {e}"));
            assert_eq!(back, b, "{enc:?} with {n} samples");
        }
    }
    let b = batch(10);
    let bin = encode_telemetry(&b, Encoding::Binary).expect("encodes");
    assert_eq!(
        bin.len(),
        12 + "loughborough".len() + "sw-101".len() + 10 * SAMPLE_BYTES
    );
    assert!(
        bin.len() * 4 < encode_telemetry(&b, Encoding::Json).expect("encodes").len(),
        "binary should be much smaller"
    );
}

fn refused(b: &TelemetryBatch, enc: Encoding) -> repoint_api::ApiError {
    decode_telemetry(&encode_telemetry(b, enc).expect("encodes"), enc, Some(KEY)).expect_err("must be refused")
}

#[test]
fn nan_and_infinity_are_refused_naming_the_field() {
    let mut b = batch(5);
    b.samples[3].current_a = f32::NAN;
    // Binary carries the NaN, and the receiver refuses it.
    let e = refused(&b, Encoding::Binary);
    assert_eq!(
        (e.reason, e.field.as_str()),
        (Reason::NotFinite, "samples[3].current_a"),
        "{e}"
    );
    // JSON has none (a writer would put null): refused by the sender, named.
    let e = encode_telemetry(&b, Encoding::Json).expect_err("no NaN in JSON");
    assert_eq!(
        (e.reason, e.field.as_str()),
        (Reason::NotFinite, "samples[3].current_a"),
        "{e}"
    );
    // A null that arrives anyway is a type error at its field.
    let json = String::from_utf8(encode_telemetry(&batch(5), Encoding::Json).expect("encodes")).expect("utf8");
    let bad = json.replacen("\"current_a\":-0.25", "\"current_a\":null", 1);
    assert_ne!(bad, json, "the test's edit applies");
    let e = decode_telemetry(bad.as_bytes(), Encoding::Json, Some(KEY)).expect_err("null");
    assert_eq!(
        (e.reason, e.field.as_str()),
        (Reason::Malformed, "samples[3].current_a"),
        "{e}"
    );
    // Written by hand, or by Python's `json.dumps`: named as not finite, with
    // the field and the token.
    let json = String::from_utf8(encode_telemetry(&batch(3), Encoding::Json).expect("encodes")).expect("utf8");
    for token in ["NaN", "Infinity", "-Infinity", "nan"] {
        let bad = json.replacen("\"current_a\":-3.25", &format!("\"current_a\":{token}"), 1);
        assert_ne!(bad, json, "the test's edit applies");
        let e = decode_telemetry(bad.as_bytes(), Encoding::Json, Some(KEY)).expect_err(token);
        assert_eq!(
            (e.reason, e.field.as_str()),
            (Reason::NotFinite, "samples[0].current_a"),
            "{token}: {e}"
        );
        assert!(
            e.to_string().contains(&format!("`{token}`")) && e.to_string().contains("no NaN"),
            "{e}"
        );
    }
    // Outside a sample, no advice to leave the sample out.
    let bad = json.replacen("\"bearer\":3", "\"bearer\":NaN", 1);
    assert_ne!(bad, json, "the test's edit applies");
    let e = decode_telemetry(bad.as_bytes(), Encoding::Json, Some(KEY)).expect_err("bearer");
    assert_eq!((e.reason, e.field.as_str()), (Reason::NotFinite, "bearer"), "{e}");
    assert!(!e.to_string().contains("leave the sample out"), "{e}");
    // Other syntax errors stay malformed.
    let bad = json.replacen("\"current_a\":-3.25", "\"current_a\":--3", 1);
    let e = decode_telemetry(bad.as_bytes(), Encoding::Json, Some(KEY)).expect_err("bad number");
    assert_eq!(e.reason, Reason::Malformed, "{e}");
    let mut b = batch(5);
    b.samples[1].supply_voltage_v = f32::INFINITY;
    let e = refused(&b, Encoding::Binary);
    assert_eq!(
        (e.reason, e.field.as_str()),
        (Reason::NotFinite, "samples[1].supply_voltage_v")
    );
}

#[test]
fn out_of_range_values_are_refused() {
    let mut b = batch(4);
    b.samples[2].cam_angle_rad = 180.0; // degrees, not radians
    let e = refused(&b, Encoding::Json);
    assert_eq!(
        (e.reason, e.field.as_str()),
        (Reason::OutOfRange, "samples[2].cam_angle_rad")
    );
    let mut b = batch(4);
    b.samples[0].t_ns = 1_765_000_000; // seconds, not ns
    assert_eq!(refused(&b, Encoding::Binary).field, "samples[0].t_ns");
}

#[test]
fn unknown_version_is_refused() {
    let mut b = batch(2);
    b.version = 2;
    for enc in [Encoding::Json, Encoding::Binary] {
        assert_eq!(refused(&b, enc).reason, Reason::UnknownVersion);
    }
}

#[test]
fn time_going_backwards_inside_a_batch_is_refused() {
    let mut b = batch(6);
    b.samples[4].t_ns = b.samples[3].t_ns;
    let e = refused(&b, Encoding::Binary);
    assert_eq!((e.reason, e.field.as_str()), (Reason::TimeBackwards, "samples[4].t_ns"));
    let mut b = batch(6);
    b.samples[2].seq = 1;
    assert_eq!(refused(&b, Encoding::Json).field, "samples[2].seq");
}

#[test]
fn oversize_batches_are_refused() {
    let b = batch(1001);
    for enc in [Encoding::Json, Encoding::Binary] {
        assert_eq!(refused(&b, enc).reason, Reason::Oversize);
    }
}

#[test]
fn truncated_and_malformed_payloads_are_refused() {
    let bin = encode_telemetry(&batch(10), Encoding::Binary).expect("encodes");
    let e = decode_telemetry(&bin[..bin.len() - 7], Encoding::Binary, Some(KEY)).expect_err("truncated");
    assert_eq!(e.reason, Reason::Truncated);
    let e = decode_telemetry(&bin[..5], Encoding::Binary, Some(KEY)).expect_err("truncated header");
    assert_eq!(e.reason, Reason::Truncated);
    let mut bad = bin.clone();
    bad[0] = b'X';
    assert_eq!(
        decode_telemetry(&bad, Encoding::Binary, Some(KEY))
            .expect_err("magic")
            .field,
        "magic"
    );
    let json = encode_telemetry(&batch(3), Encoding::Json).expect("encodes");
    let e = decode_telemetry(&json[..json.len() / 2], Encoding::Json, Some(KEY)).expect_err("cut");
    assert_eq!(e.reason, Reason::Truncated);
    let wrong_type =
        String::from_utf8(json)
            .expect("utf8")
            .replacen("\"current_a\":-3.25", "\"current_a\":\"lots\"", 1);
    let e = decode_telemetry(wrong_type.as_bytes(), Encoding::Json, Some(KEY)).expect_err("type");
    assert_eq!(
        (e.reason, e.field.as_str()),
        (Reason::Malformed, "samples[0].current_a"),
        "{e}"
    );
    // Binary sent as JSON, and vice versa.
    assert_eq!(
        decode_telemetry(&bin, Encoding::Json, Some(KEY)).expect_err("x").reason,
        Reason::Malformed
    );
    assert!(Encoding::parse("text/plain").is_err());
}

#[test]
fn keys_are_checked_and_must_match_the_body() {
    assert_eq!(
        Key::parse(KEY).expect("valid"),
        Key::Telemetry {
            site: SiteId::new("loughborough").expect("valid"),
            switch: SwitchId::new("sw-101").expect("valid"),
            bearer: BearerNumber::new(3).expect("valid")
        }
    );
    for bad in [
        "repoint/Lough/sw/bearer/1/telemetry",
        "repoint/a b/sw/bearer/1/telemetry",
        "repoint/site/sw/bearer/0/telemetry",
        "repoint/site/sw/bearer/x/telemetry",
        "other/site/sw/events",
        "repoint/site/sw/unknown",
    ] {
        assert_eq!(Key::parse(bad).expect_err(bad).reason, Reason::MalformedKey, "{bad}");
    }
    let b = batch(2);
    let bytes = encode_telemetry(&b, Encoding::Binary).expect("encodes");
    let e = decode_telemetry(
        &bytes,
        Encoding::Binary,
        Some(&keys::telemetry(
            &b.site,
            &b.switch,
            BearerNumber::new(2).expect("valid"),
        )),
    )
    .expect_err("wrong bearer");
    assert_eq!(e.reason, Reason::MalformedKey);
}

#[test]
fn events_are_validated_against_their_key() {
    use repoint_api::{Event, EventMessage, Position};
    let ev = |event: Event| EventMessage {
        version: 1,
        site: SiteId::new("site-1").expect("valid"),
        switch: SwitchId::new("sw-001").expect("valid"),
        t_ns: 1_767_225_600_000_000_000,
        event,
    };
    let key = "repoint/site-1/sw-001/events";
    let good = ev(Event::ThrowCommanded {
        to: Position::Reverse,
        request_id: Some("r1".into()),
    });
    let bytes = serde_json::to_vec(&good).expect("valid");
    assert_eq!(EventMessage::decode(&bytes, Some(key)).expect("valid"), good);

    let e = EventMessage::decode(&bytes, Some("repoint/site-1/sw-002/events")).expect_err("refused");
    assert_eq!((e.reason, e.field.as_str()), (Reason::MalformedKey, "key"));

    // A bearer number outside 1-16 cannot be made, only sent.
    let bad = br#"{"version":1,"site":"site-1","switch":"sw-001","t_ns":1767225600000000000,"event":{"kind":"drive_fault","bearer":0,"tripped":true}}"#;
    let e = EventMessage::decode(bad, Some(key)).expect_err("refused");
    assert_eq!(
        (e.reason, e.field.as_str()),
        (Reason::OutOfRange, "event.bearer"),
        "{e}"
    );
    assert_eq!(e.detail, "must be 1 to 16, got 0");
    // So can a bad id, refused with the reason its type gives.
    let bad = br#"{"version":1,"site":"Site-1","switch":"sw-001","t_ns":1767225600000000000,"event":{"kind":"drive_fault","bearer":1,"tripped":true}}"#;
    let e = EventMessage::decode(bad, None).expect_err("refused");
    assert_eq!((e.reason, e.field.as_str()), (Reason::MalformedKey, "site"), "{e}");
    assert!(e.detail.starts_with("`Site-1` contains `S`"), "{e}");

    let e = EventMessage::decode(
        br#"{"version":1,"site":"site-1","switch":"sw-001","t_ns":5,"event":{"kind":"explode"}}"#,
        Some(key),
    )
    .expect_err("refused");
    assert_eq!(e.reason, Reason::Malformed);
    assert!(e.field.starts_with("event"), "{}", e.field);

    let e = EventMessage::decode(&bytes[..bytes.len() - 3], Some(key)).expect_err("refused");
    assert_eq!(e.reason, Reason::Truncated);
}

#[test]
fn a_batch_stamped_too_far_ahead_of_the_receiver_is_refused_naming_the_sample() {
    let b = batch(5);
    let last = b.samples.last().map(|s| s.t_ns).expect("samples");
    // Up to a minute ahead of the receiver's clock is a drifting drive: taken.
    assert!(b.check_received(last - repoint_api::telemetry::MAX_AHEAD_NS).is_ok());
    let e = b
        .check_received(last - repoint_api::telemetry::MAX_AHEAD_NS - 1)
        .expect_err("refused");
    assert_eq!(e.reason, Reason::FutureTime);
    assert_eq!(e.field, "samples[4].t_ns");
    assert_eq!(e.reason.as_str(), "future_time");
    // No overflow at the ends of time.
    assert!(b.check_received(i64::MAX).is_ok());
    assert!(b.check_received(i64::MIN).is_err());
}

#[test]
fn one_spelling_only_reserved_and_padding_bytes_zero() {
    for k in [
        "repoint/loughborough/sw-101/bearer/01/telemetry",
        "repoint/loughborough/sw-101/bearer/+1/telemetry",
        "repoint/loughborough/sw-101/bearer/ 1/telemetry",
        "repoint/loughborough/sw-101/bearer/0/telemetry",
    ] {
        let e = Key::parse(k).expect_err(k);
        assert_eq!(
            (e.reason, e.field.as_str()),
            (Reason::MalformedKey, "key.bearer"),
            "{k}"
        );
    }
    assert!(Key::parse("repoint/loughborough/sw-101/bearer/12/telemetry").is_ok());
    let b = batch(2);
    let good = encode_telemetry(&b, Encoding::Binary).expect("encodes");
    let mut reserved = good.clone();
    reserved[9] = 1;
    let e = decode_telemetry(&reserved, Encoding::Binary, Some(KEY)).expect_err("reserved");
    assert_eq!((e.reason, e.field.as_str()), (Reason::Malformed, "reserved"));
    // The second sample's padding: after seq, t_ns, angle (3 x 8) and 7 f32 and the status.
    let header = repoint_api::codec::HEADER_BYTES + b.site.len() + b.switch.len();
    let mut padded = good.clone();
    padded[header + SAMPLE_BYTES + 24 + 28 + 2] = 7;
    let e = decode_telemetry(&padded, Encoding::Binary, Some(KEY)).expect_err("padding");
    assert_eq!((e.reason, e.field.as_str()), (Reason::Malformed, "samples[1].padding"));
    assert!(decode_telemetry(&good, Encoding::Binary, Some(KEY)).is_ok());
}
