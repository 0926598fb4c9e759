//! The two encodings of a telemetry batch, told apart by the Zenoh encoding of the
//! sample that carries it.
//!
//! - JSON (`application/json;repoint.telemetry.v1`): any client can write it.
//! - Binary (`application/octet-stream;repoint.telemetry.v1`): a fixed little-endian
//!   layout, 56 bytes a sample. Chosen over CBOR or MessagePack because a
//!   controller's firmware can write it with a struct and `memcpy`, a Python
//!   logger with one `struct.pack` format, and a decoder validates it by length
//!   arithmetic before reading a value; it is about a fifth of the JSON's size.
//!
//! Binary layout (all little-endian):
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 4 | magic `RPTB` |
//! | 4 | 2 | version (u16) |
//! | 6 | 1 | bearer (u8) |
//! | 7 | 1 | site length `S` (u8) |
//! | 8 | 1 | switch length `W` (u8) |
//! | 9 | 1 | reserved, 0 |
//! | 10 | 2 | sample count `N` (u16) |
//! | 12 | S | site (ASCII) |
//! | 12+S | W | switch (ASCII) |
//! | 12+S+W | 56·N | samples |
//!
//! Each sample: `seq` u64, `t_ns` i64, `motor_angle_rad` f64, then f32
//! `terminal_voltage_v`, `current_a`, `motor_speed_rad_s`, `cam_angle_rad`,
//! `motor_temperature_c`, `gearhead_temperature_c`, `supply_voltage_v`, then
//! `drive_status` u8 and 3 zero bytes.

use crate::error::{ApiError, Reason};
use crate::ids::{BearerNumber, SiteId, SwitchId};
use crate::keys::Key;
use crate::telemetry::{DriveStatus, MAX_SAMPLES, Sample, TelemetryBatch};

pub const JSON_ENCODING: &str = "application/json;repoint.telemetry.v1";
pub const BINARY_ENCODING: &str = "application/octet-stream;repoint.telemetry.v1";
pub const MAGIC: &[u8; 4] = b"RPTB";
pub const HEADER_BYTES: usize = 12;
pub const SAMPLE_BYTES: usize = 56;
/// Larger payloads are refused before parsing.
pub const MAX_PAYLOAD_BYTES: usize = 1 << 20;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    Json,
    Binary,
}

impl Encoding {
    pub fn as_str(self) -> &'static str {
        match self {
            Encoding::Json => JSON_ENCODING,
            Encoding::Binary => BINARY_ENCODING,
        }
    }

    /// From a Zenoh encoding string (`prefix;schema`).
    pub fn parse(s: &str) -> Result<Self, ApiError> {
        match s {
            JSON_ENCODING => Ok(Encoding::Json),
            BINARY_ENCODING => Ok(Encoding::Binary),
            other => Err(ApiError::new(
                Reason::UnknownEncoding,
                "encoding",
                format!("`{other}`; expected `{JSON_ENCODING}` or `{BINARY_ENCODING}`"),
            )),
        }
    }
}

/// Encode a batch. JSON has no NaN or infinity (a JSON writer would put `null`,
/// which no receiver takes), so a non-finite value is refused here, naming its
/// field; the binary layout carries any value, and receivers judge it.
pub fn encode_telemetry(batch: &TelemetryBatch, enc: Encoding) -> Result<Vec<u8>, ApiError> {
    match enc {
        Encoding::Json => {
            for (at, s) in batch.samples.iter().enumerate() {
                if let Some(field) = s.non_finite_field() {
                    return Err(ApiError::new(
                        Reason::NotFinite,
                        format!("samples[{at}].{field}"),
                        "JSON has no NaN or infinity: send it as binary, or leave the sample out",
                    ));
                }
            }
            serde_json::to_vec(batch).map_err(|e| ApiError::new(Reason::Malformed, "payload", e.to_string()))
        }
        Encoding::Binary => Ok(encode_binary(batch)),
    }
}

/// Decode and validate a batch; `key` (the Zenoh key it arrived on) must agree.
pub fn decode_telemetry(payload: &[u8], enc: Encoding, key: Option<&str>) -> Result<TelemetryBatch, ApiError> {
    let key = key.map(Key::parse).transpose()?;
    if payload.len() > MAX_PAYLOAD_BYTES {
        return Err(ApiError::new(
            Reason::Oversize,
            "payload",
            format!("{} bytes, at most {MAX_PAYLOAD_BYTES}", payload.len()),
        ));
    }
    let batch = match enc {
        Encoding::Json => decode_json(payload)?,
        Encoding::Binary => decode_binary(payload)?,
    };
    batch.validate(key.as_ref())?;
    Ok(batch)
}

fn decode_json(payload: &[u8]) -> Result<TelemetryBatch, ApiError> {
    from_json(payload)
}

/// Parse any contract message from JSON, naming the field that failed.
pub(crate) fn from_json<T: serde::de::DeserializeOwned>(payload: &[u8]) -> Result<T, ApiError> {
    let de = &mut serde_json::Deserializer::from_slice(payload);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        let field = if path == "." { "payload".into() } else { path };
        if let Some(token) = non_finite_token(payload, &inner) {
            let or = if field.starts_with("samples[") {
                ", or leave the sample out"
            } else {
                ""
            };
            return ApiError::new(
                Reason::NotFinite,
                field,
                format!(
                    "`{token}` (line {} column {}) is no number in JSON, which has no NaN or infinity: send a finite value{or}",
                    inner.line(),
                    inner.column()
                ),
            );
        }
        if let Some(e) = typed_error(&field, &inner) {
            return e;
        }
        let reason = if inner.is_eof() {
            Reason::Truncated
        } else {
            Reason::Malformed
        };
        ApiError::new(reason, field, inner.to_string())
    })
}

/// A value one of the contract's types refused as it was made (an id, a bearer
/// number: `crate::ids`), with the reason and detail it gave rather than
/// `malformed`. Serde carries the type's error as text: `ApiError`'s `Display`.
fn typed_error(field: &str, e: &serde_json::Error) -> Option<ApiError> {
    use strum::IntoEnumIterator;
    if e.classify() != serde_json::error::Category::Data {
        return None;
    }
    let text = e.to_string();
    let reason = Reason::iter().find(|r| text.starts_with(&format!("{} in `", r.as_str())))?;
    let (head, detail) = text.split_once("`: ")?;
    // serde_json appends where it stopped.
    let detail = detail.rsplit_once(" at line ").map_or(detail, |(d, _)| d);
    // Inside an internally tagged enum (`event`, the contract's only one) serde
    // buffers the content, so the path stops at the enum; the type named its
    // own field (`bearer`). Anywhere else the path is the value's own.
    let own = head.split_once(" in `").map_or("", |(_, f)| f);
    let field = match field.rsplit('.').next() {
        Some("event") if !own.is_empty() => format!("{field}.{own}"),
        _ => field.to_string(),
    };
    Some(ApiError::new(reason, field, detail))
}

/// The non-finite number a JSON writer put where a syntax error stopped the
/// parse (Python's `json.dumps` writes `NaN`, `Infinity` and `-Infinity`),
/// which JSON does not have: named, rather than "expected value".
fn non_finite_token(payload: &[u8], e: &serde_json::Error) -> Option<&'static str> {
    if e.classify() != serde_json::error::Category::Syntax || e.line() == 0 {
        return None;
    }
    let line_start = (payload.split(|&b| b == b'\n'))
        .take(e.line() - 1)
        .map(|l| l.len() + 1)
        .sum::<usize>();
    // The column is of the byte the parser stopped at (1-based): the token's
    // first, or the one after a sign.
    let at = line_start + e.column().saturating_sub(1);
    let from = at.saturating_sub(1).min(payload.len());
    let near = &payload[from..payload.len().min(at + 10)];
    ["-Infinity", "Infinity", "NaN", "-inf", "inf", "nan"]
        .into_iter()
        .find(|t| (0..near.len().min(2)).any(|k| near[k..].starts_with(t.as_bytes())))
}

fn encode_binary(b: &TelemetryBatch) -> Vec<u8> {
    let (site, switch) = (b.site.as_bytes(), b.switch.as_bytes());
    let mut out = Vec::with_capacity(HEADER_BYTES + site.len() + switch.len() + SAMPLE_BYTES * b.samples.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&b.version.to_le_bytes());
    out.push(b.bearer.get());
    out.push(site.len().min(255) as u8);
    out.push(switch.len().min(255) as u8);
    out.push(0);
    out.extend_from_slice(&(b.samples.len().min(u16::MAX as usize) as u16).to_le_bytes());
    out.extend_from_slice(&site[..site.len().min(255)]);
    out.extend_from_slice(&switch[..switch.len().min(255)]);
    for s in &b.samples {
        out.extend_from_slice(&s.seq.to_le_bytes());
        out.extend_from_slice(&s.t_ns.to_le_bytes());
        out.extend_from_slice(&s.motor_angle_rad.to_le_bytes());
        for v in [
            s.terminal_voltage_v,
            s.current_a,
            s.motor_speed_rad_s,
            s.cam_angle_rad,
            s.motor_temperature_c,
            s.gearhead_temperature_c,
            s.supply_voltage_v,
        ] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&[s.drive_status as u8, 0, 0, 0]);
    }
    out
}

/// Little-endian reads from a slice already checked to be long enough.
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut a = [0u8; N];
        a.copy_from_slice(&self.bytes[self.at..self.at + N]);
        self.at += N;
        a
    }
    fn f32(&mut self) -> f32 {
        f32::from_le_bytes(self.take())
    }
}

fn decode_binary(p: &[u8]) -> Result<TelemetryBatch, ApiError> {
    let truncated = |detail: String| ApiError::new(Reason::Truncated, "payload", detail);
    if p.len() < HEADER_BYTES {
        return Err(truncated(format!(
            "{} bytes, the header alone is {HEADER_BYTES}",
            p.len()
        )));
    }
    if &p[..4] != MAGIC {
        return Err(ApiError::new(
            Reason::Malformed,
            "magic",
            format!("{:?}, expected `RPTB`", &p[..4]),
        ));
    }
    let version = u16::from_le_bytes([p[4], p[5]]);
    check_version(version)?;
    let (bearer, site_len, switch_len) = (p[6], usize::from(p[7]), usize::from(p[8]));
    let count = usize::from(u16::from_le_bytes([p[10], p[11]]));
    // Reserved bytes are zero: a non-zero one is a writer of another layout.
    if p[9] != 0 {
        return Err(ApiError::new(
            Reason::Malformed,
            "reserved",
            format!("header byte 9 is reserved and must be 0, got {}", p[9]),
        ));
    }
    if count > MAX_SAMPLES {
        return Err(ApiError::new(
            Reason::Oversize,
            "samples",
            format!("{count} samples, at most {MAX_SAMPLES}"),
        ));
    }
    let need = HEADER_BYTES + site_len + switch_len + count * SAMPLE_BYTES;
    if p.len() < need {
        return Err(truncated(format!("{} bytes, the header declares {need}", p.len())));
    }
    if p.len() > need {
        return Err(ApiError::new(
            Reason::Malformed,
            "payload",
            format!("{} bytes, the header declares {need}", p.len()),
        ));
    }
    let text = |range: std::ops::Range<usize>, field: &str| {
        std::str::from_utf8(&p[range]).map_err(|_| ApiError::new(Reason::Malformed, field, "not UTF-8"))
    };
    let site = SiteId::new(text(HEADER_BYTES..HEADER_BYTES + site_len, "site")?)?;
    let switch = SwitchId::new(text(
        HEADER_BYTES + site_len..HEADER_BYTES + site_len + switch_len,
        "switch",
    )?)?;
    let bearer = BearerNumber::new(bearer)?;
    let mut r = Reader {
        bytes: p,
        at: HEADER_BYTES + site_len + switch_len,
    };
    let mut samples = Vec::with_capacity(count);
    for i in 0..count {
        let seq = u64::from_le_bytes(r.take());
        let t_ns = i64::from_le_bytes(r.take());
        let motor_angle_rad = f64::from_le_bytes(r.take());
        let (v, c, w, cam, tm, tg, vs) = (r.f32(), r.f32(), r.f32(), r.f32(), r.f32(), r.f32(), r.f32());
        let [status, pad @ ..] = r.take::<4>();
        if pad != [0; 3] {
            return Err(ApiError::new(
                Reason::Malformed,
                format!("samples[{i}].padding"),
                format!("the 3 bytes after drive_status must be 0, got {pad:?}"),
            ));
        }
        let drive_status = DriveStatus::from_u8(status).ok_or_else(|| {
            ApiError::new(
                Reason::Malformed,
                format!("samples[{i}].drive_status"),
                format!("unknown status {status}"),
            )
        })?;
        samples.push(Sample {
            seq,
            t_ns,
            terminal_voltage_v: v,
            current_a: c,
            motor_speed_rad_s: w,
            motor_angle_rad,
            cam_angle_rad: cam,
            motor_temperature_c: tm,
            gearhead_temperature_c: tg,
            supply_voltage_v: vs,
            drive_status,
        });
    }
    Ok(TelemetryBatch {
        version,
        site,
        switch,
        bearer,
        samples,
    })
}

/// Refuse a message of another contract version.
pub(crate) fn check_version(version: u16) -> Result<(), ApiError> {
    if version == crate::VERSION {
        Ok(())
    } else {
        Err(ApiError::new(
            Reason::UnknownVersion,
            "version",
            format!("{version} (this service speaks {})", crate::VERSION),
        ))
    }
}
