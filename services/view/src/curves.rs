//! A chosen throw against its reference, in the viewer: what the REST curves
//! endpoint draws as a PNG, as series a maintainer can hover, hide and zoom.
//!
//! ```text
//! {site}/{switch}/throw/{id}/bearer/{n}/by_cam_angle/{quantity}/{this,reference,band_low,band_high,deviation,compare}
//! {site}/{switch}/throw/{id}/bearer/{n}/by_time/{quantity}
//! {site}/{switch}/throw/{id}/summary                      text: the throw, its reference, bins outside the band
//! ```
//!
//! Against cam angle on the `cam_angle_deg` timeline (a sequence: the bins'
//! centres in whole degrees), against time on `throw_time` (since the throw's
//! start). Series names and colours are static, logged once per series.

use re_sdk::RecordingStream;
use re_sdk::log::TimeColumn;
use repoint_twin_core::curves::ThrowCurves;
use repoint_twin_core::view::ViewConfig;

use crate::ViewError;

/// The timeline of the curves against cam angle, degrees.
pub const ANGLE_TIMELINE: &str = "cam_angle_deg";
/// The timeline of the curves against time since the throw's start.
pub const THROW_TIMELINE: &str = "throw_time";

const THIS: [u8; 3] = [31, 119, 180];
const REFERENCE: [u8; 3] = [40, 40, 40];
const BAND: [u8; 3] = [170, 170, 170];
const DEVIATION: [u8; 3] = [214, 39, 40];
const COMPARE: [u8; 3] = [255, 127, 14];
const MODEL: [u8; 3] = [44, 160, 44];

/// Open a recording on `cfg`'s sinks, log `c` into it, and close it (the
/// file complete, the viewer sent everything, or an error within [`crate::FLUSH_TIMEOUT`]).
pub fn show(cfg: &ViewConfig, c: &ThrowCurves) -> Result<(), ViewError> {
    let rec = crate::open(cfg)?;
    crate::blueprint::send_curves(&rec, c)?;
    log_throw_curves(&rec, c)?;
    rec.flush_with_timeout(crate::FLUSH_TIMEOUT)
        .map_err(|e| ViewError::Rerun(format!("not everything reached the recording's sinks: {e}")))
}

/// Log every bearer's curves of `c` into `rec`.
pub fn log_throw_curves(rec: &RecordingStream, c: &ThrowCurves) -> Result<(), ViewError> {
    let t = &c.throw;
    let id = t.id.unwrap_or(0);
    let root = format!("{}/{}/throw/{id}", t.site, t.switch);
    let this = format!("throw {id}");
    let reference = format!("reference (throws {})", join(&c.reference_throws));
    let compare = c.compare.as_ref().map_or_else(
        || "compared throw".to_string(),
        |r| format!("throw {}", r.id.unwrap_or(0)),
    );
    for b in &c.bearers {
        let bearer = format!("{root}/bearer/{}", b.bearer);
        let degrees: Vec<i64> = b.cam_angle_rad.iter().map(|r| r.to_degrees().round() as i64).collect();
        for q in &b.by_cam_angle {
            let path = format!("{bearer}/by_cam_angle/{}", q.quantity);
            let curves = [
                ("this", this.as_str(), THIS, Some(&q.value)),
                ("reference", reference.as_str(), REFERENCE, q.reference.as_ref()),
                ("band_low", "band, low", BAND, q.reference_lo.as_ref()),
                ("band_high", "band, high", BAND, q.reference_hi.as_ref()),
                (
                    "deviation",
                    "deviation from the reference",
                    DEVIATION,
                    q.deviation.as_ref(),
                ),
                ("compare", compare.as_str(), COMPARE, q.compare.as_ref()),
            ];
            for (leaf, name, colour, values) in curves {
                let Some(values) = values else { continue };
                let path = format!("{path}/{leaf}");
                style(rec, &path, name, colour)?;
                send(rec, &path, ANGLE_TIMELINE, &degrees, values, Axis::Sequence)?;
            }
        }
        let nanos: Vec<i64> = b.time_s.iter().map(|s| (s * 1e9).round() as i64).collect();
        for s in &b.by_time {
            let path = format!("{bearer}/by_time/{}", s.quantity);
            let colour = if s.quantity.starts_with("model_") { MODEL } else { THIS };
            style(rec, &path, &s.quantity, colour)?;
            send(rec, &path, THROW_TIMELINE, &nanos, &s.values, Axis::Duration)?;
        }
    }
    rec.log_static(
        format!("{root}/summary"),
        &re_sdk_types::archetypes::TextDocument::new(summary(c)),
    )
    .map_err(rerun_error)?;
    Ok(())
}

/// What the curves say in words: the throw, its reference, and per bearer and
/// quantity the bins outside the band.
pub fn summary(c: &ThrowCurves) -> String {
    let t = &c.throw;
    let mut s = format!(
        "{}/{} throw {} ({}): {}, peak current {:.2} A\n",
        t.site,
        t.switch,
        t.id.unwrap_or(0),
        t.direction.words(),
        t.outcome.as_str().replace('_', " "),
        t.peak_current_a
    );
    match &c.reference_missing {
        Some(why) => s.push_str(&format!("no reference: {why}\n")),
        None => s.push_str(&format!("reference: throws {}\n", join(&c.reference_throws))),
    }
    for b in &c.bearers {
        for q in b.by_cam_angle.iter().filter(|q| q.reference.is_some()) {
            s.push_str(&format!(
                "bearer {} {}: {} of {} bins outside the band\n",
                b.bearer,
                q.quantity,
                q.bins_outside_band,
                q.value.len()
            ));
        }
    }
    s
}

fn join(ids: &[i64]) -> String {
    ids.iter().map(i64::to_string).collect::<Vec<_>>().join(", ")
}

fn rerun_error(e: impl std::fmt::Display) -> ViewError {
    ViewError::Rerun(e.to_string())
}

fn style(rec: &RecordingStream, path: &str, name: &str, colour: [u8; 3]) -> Result<(), ViewError> {
    rec.log_static(
        path,
        &re_sdk_types::archetypes::SeriesLines::new()
            .with_names([name])
            .with_colors([colour]),
    )
    .map_err(rerun_error)
}

enum Axis {
    Sequence,
    Duration,
}

/// One series as a single chunk: the bins or samples that have a value.
fn send(
    rec: &RecordingStream,
    path: &str,
    timeline: &'static str,
    x: &[i64],
    values: &[Option<f64>],
    axis: Axis,
) -> Result<(), ViewError> {
    let (x, v): (Vec<i64>, Vec<f64>) = x
        .iter()
        .zip(values)
        .filter_map(|(x, v)| v.filter(|v| v.is_finite()).map(|v| (*x, v)))
        .unzip();
    if x.is_empty() {
        return Ok(());
    }
    let index = match axis {
        Axis::Sequence => TimeColumn::new_sequence(timeline, x),
        Axis::Duration => TimeColumn::new_duration_nanos(timeline, x),
    };
    let columns = re_sdk_types::archetypes::Scalars::new(v)
        .columns_of_unit_batches()
        .map_err(rerun_error)?;
    rec.send_columns(path, [index], columns).map_err(rerun_error)
}
