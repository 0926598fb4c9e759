//! Throw curves, as maintainers of point machines read them: each bearer's
//! current (its force), speed and cam torque through the throw, against time
//! and against cam angle, beside the switch's reference curve from the throws
//! its baseline was learnt from, and the deviation from it.
//!
//! Against cam angle every quantity is the mean of its samples in each of
//! `CAM_BINS` bins over [0, π] (by the measured cam angle, during the throw
//! itself: the margins sit at the end stops). The reference is, per bin, the
//! mean over the reference throws of their bin means; its band is
//! ±max(2σ, 5 % of the reference's peak): σ across the reference throws, with a
//! floor because a baseline of three throws a direction gives a poor σ (an
//! assumption, not from the paper).

use repoint_api::{BearerNumber, SwitchRef};
use repoint_twin_core::Channel;
pub use repoint_twin_core::curves::{AngleQuantity, BearerCurves, CAM_BINS, Series, ThrowCurves};

use crate::recordings::{BearerSeries, StoredRecording};
use crate::store::{Store, StoreError};

/// The band's floor, as a share of the reference's peak magnitude.
const BAND_FLOOR: f64 = 0.05;
/// Quantities drawn against cam angle, with a reference each.
pub const BY_ANGLE: [Channel; 5] = [
    Channel::Current,
    Channel::ModelCurrent,
    Channel::MotorSpeed,
    Channel::ModelMotorSpeed,
    Channel::ModelCamTorque,
];
/// Quantities drawn against time.
pub const BY_TIME: [Channel; 7] = [
    Channel::Current,
    Channel::ModelCurrent,
    Channel::MotorSpeed,
    Channel::ModelMotorSpeed,
    Channel::CamAngle,
    Channel::ModelCamAngle,
    Channel::ModelCamTorque,
];

/// Every channel the curves read from a recording.
pub fn channels_needed() -> Vec<Channel> {
    let mut c: Vec<Channel> = BY_TIME.iter().chain(&BY_ANGLE).copied().collect();
    c.sort();
    c.dedup();
    c
}

/// Bin means of `c` against the measured cam angle, over the throw itself.
pub fn bin(b: &BearerSeries, c: Channel, started_ns: i64, ended_ns: i64) -> Vec<Option<f64>> {
    let mut sum = [0.0; CAM_BINS];
    let mut n = [0u32; CAM_BINS];
    let cams = b.channel(Channel::CamAngle);
    for (i, v) in b.channel(c).iter().enumerate() {
        let (Some(v), Some(Some(cam)), Some(t)) = (v, cams.get(i), b.t_ns.get(i)) else {
            continue;
        };
        if !(started_ns..=ended_ns).contains(t) {
            continue;
        }
        let k = ((cam / std::f64::consts::PI) * CAM_BINS as f64).floor();
        if (0.0..CAM_BINS as f64).contains(&k) {
            sum[k as usize] += v;
            n[k as usize] += 1;
        }
    }
    (0..CAM_BINS)
        .map(|k| (n[k] > 0).then(|| sum[k] / f64::from(n[k])))
        .collect()
}

/// Mean, low and high edge of the band per bin, over the reference throws' bins.
/// A value per cam-angle bin (none: no sample there).
pub type Bins = Vec<Option<f64>>;

pub fn reference(throws: &[Bins]) -> (Bins, Bins, Bins) {
    let stats: Vec<Option<(f64, f64)>> = (0..CAM_BINS)
        .map(|k| {
            let v: Vec<f64> = throws.iter().filter_map(|t| t.get(k).copied().flatten()).collect();
            if v.is_empty() {
                return None;
            }
            let m = v.iter().sum::<f64>() / v.len() as f64;
            let var = if v.len() > 1 {
                v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64
            } else {
                0.0
            };
            Some((m, var.sqrt()))
        })
        .collect();
    let peak = stats.iter().flatten().map(|s| s.0.abs()).fold(0.0, f64::max);
    let half = |s: &(f64, f64)| (2.0 * s.1).max(BAND_FLOOR * peak);
    (
        stats.iter().map(|s| s.map(|s| s.0)).collect(),
        stats.iter().map(|s| s.as_ref().map(|s| s.0 - half(s))).collect(),
        stats.iter().map(|s| s.as_ref().map(|s| s.0 + half(s))).collect(),
    )
}

/// The curves of `throw` against its reference throws and, if given, another.
pub fn curves(
    throw: &StoredRecording,
    references: &[StoredRecording],
    compare: Option<&StoredRecording>,
) -> ThrowCurves {
    let t = &throw.record;
    let centres: Vec<f64> = (0..CAM_BINS)
        .map(|k| (k as f64 + 0.5) * std::f64::consts::PI / CAM_BINS as f64)
        .collect();
    let bins_of = |r: &StoredRecording, bearer: BearerNumber, c: Channel| {
        r.bearers
            .iter()
            .find(|b| b.bearer == bearer)
            .map(|b| bin(b, c, r.record.started_ns, r.record.ended_ns))
    };
    let bearers = throw
        .bearers
        .iter()
        .map(|b| {
            let by_cam_angle = BY_ANGLE
                .iter()
                .map(|&c| {
                    let value = bin(b, c, t.started_ns, t.ended_ns);
                    let refs: Vec<Vec<Option<f64>>> =
                        references.iter().filter_map(|r| bins_of(r, b.bearer, c)).collect();
                    let (mean, lo, hi) = reference(&refs);
                    let has = !refs.is_empty();
                    let deviation: Vec<Option<f64>> =
                        value.iter().zip(&mean).map(|(v, m)| Some((*v)? - (*m)?)).collect();
                    let outside = (0..CAM_BINS)
                        .filter(|&k| matches!((value[k], lo[k], hi[k]), (Some(v), Some(l), Some(h)) if v < l || v > h))
                        .count();
                    AngleQuantity {
                        quantity: c.name().into(),
                        value,
                        reference: has.then_some(mean),
                        reference_lo: has.then_some(lo),
                        reference_hi: has.then_some(hi),
                        deviation: has.then_some(deviation),
                        bins_outside_band: outside,
                        compare: compare.and_then(|r| bins_of(r, b.bearer, c)),
                    }
                })
                .collect();
            BearerCurves {
                bearer: b.bearer,
                time_s: b.t_ns.iter().map(|&x| (x - t.started_ns) as f64 * 1e-9).collect(),
                by_time: BY_TIME
                    .iter()
                    .map(|&c| Series {
                        quantity: c.name().into(),
                        values: b.channel(c).to_vec(),
                    })
                    .collect(),
                cam_angle_rad: centres.clone(),
                by_cam_angle,
            }
        })
        .collect();
    ThrowCurves {
        throw: t.clone(),
        reference_throws: references.iter().filter_map(|r| r.record.id).collect(),
        reference_missing: references.is_empty().then(|| {
            format!(
                "no reference throws {} yet: the baseline in force at this throw has not been learnt",
                t.direction.words()
            )
        }),
        compare: compare.map(|c| c.record.clone()),
        bearers,
    }
}

/// Why a throw's curves could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum CurvesError {
    /// `field` names the request's part (`id` or `compare`).
    #[error("`{field}`: {switch} has no throw {id} with its samples kept")]
    NotRecorded {
        field: &'static str,
        switch: SwitchRef,
        id: i64,
    },
    #[error(transparent)]
    Store(#[from] StoreError),
}

/// Throw `id` of a switch read from the store with its reference throws (same
/// direction, learnt into the baseline in force at it) and, if asked, another
/// throw to compare; drawn by [`curves`].
pub async fn load(store: &Store, sw: &SwitchRef, id: i64, compare: Option<i64>) -> Result<ThrowCurves, CurvesError> {
    let needed = channels_needed();
    let (site, switch) = (sw.site.as_str(), sw.switch.as_str());
    let recorded = |field: &'static str, id: i64| {
        let needed = &needed;
        async move {
            match store.recording(site, switch, id, needed).await? {
                Some(r) if r.record.recorded => Ok(r),
                _ => Err(CurvesError::NotRecorded {
                    field,
                    switch: sw.clone(),
                    id,
                }),
            }
        }
    };
    let rec = recorded("id", id).await?;
    let compare = match compare {
        Some(c) => Some(recorded("compare", c).await?),
        None => None,
    };
    let ids = store
        .reference_throws(site, switch, rec.record.direction, rec.record.started_ns)
        .await?;
    let mut refs = Vec::with_capacity(ids.len());
    for r in ids {
        // A reference throw whose samples have aged out is left out of the reference.
        if let Some(r) = store.recording(site, switch, r, &needed).await? {
            refs.push(r);
        }
    }
    Ok(curves(&rec, &refs, compare.as_ref()))
}

/// The curves as CSV, long form: `bearer,against,x,quantity,value`.
pub fn csv(c: &ThrowCurves) -> String {
    let mut out = String::from("bearer,against,x,quantity,value\n");
    let cell = |v: Option<f64>| v.map_or(String::new(), |v| v.to_string());
    for b in &c.bearers {
        for s in &b.by_time {
            for (x, v) in b.time_s.iter().zip(&s.values) {
                out.push_str(&format!("{},time_s,{x},{},{}\n", b.bearer, s.quantity, cell(*v)));
            }
        }
        for q in &b.by_cam_angle {
            let mut rows = vec![(q.quantity.clone(), Some(&q.value))];
            for (prefix, v) in [
                ("reference", &q.reference),
                ("reference_lo", &q.reference_lo),
                ("reference_hi", &q.reference_hi),
                ("deviation", &q.deviation),
                ("compare", &q.compare),
            ] {
                rows.push((format!("{prefix}_{}", q.quantity), v.as_ref()));
            }
            for (name, values) in rows {
                let Some(values) = values else { continue };
                for (x, v) in b.cam_angle_rad.iter().zip(values) {
                    out.push_str(&format!("{},cam_angle_rad,{x},{name},{}\n", b.bearer, cell(*v)));
                }
            }
        }
    }
    out
}

/// The curves as a PNG: per bearer, current and cam torque against cam angle
/// (degrees), the reference band grey, the deviation from the reference red.
pub fn png(c: &ThrowCurves) -> Result<Vec<u8>, repoint_report::ReportError> {
    use repoint_report::plot::{Fill, Panel, Series as Line, render_png};
    let t = &c.throw;
    let deg = |r: f64| r.to_degrees();
    let titles: Vec<(String, String)> = c
        .bearers
        .iter()
        .map(|b| {
            let head = format!(
                "{}/{} throw {} ({}), bearer {}",
                t.site,
                t.switch,
                t.id.unwrap_or(0),
                t.direction.words(),
                b.bearer
            );
            (format!("{head}: current"), format!("{head}: model cam torque"))
        })
        .collect();
    let mut panels = Vec::new();
    for (b, (t_current, t_torque)) in c.bearers.iter().zip(&titles) {
        for (channel, title, unit) in [
            (Channel::Current, t_current, "current, A"),
            (Channel::ModelCamTorque, t_torque, "cam torque, N·m"),
        ] {
            let Some(q) = b.by_cam_angle.iter().find(|q| q.quantity == channel.name()) else {
                continue;
            };
            let pts = |v: &[Option<f64>]| -> Vec<(f64, f64)> {
                b.cam_angle_rad
                    .iter()
                    .zip(v)
                    .map(|(x, v)| (deg(*x), v.unwrap_or(f64::NAN)))
                    .collect()
            };
            let mut series = vec![Line {
                name: "this throw",
                points: pts(&q.value),
            }];
            let mut fills = Vec::new();
            if let (Some(m), Some(lo), Some(hi)) = (&q.reference, &q.reference_lo, &q.reference_hi) {
                series.push(Line {
                    name: "reference",
                    points: pts(m),
                });
                fills.push(Fill {
                    name: "reference band",
                    deviation: false,
                    lower: pts(lo),
                    upper: pts(hi),
                });
                fills.push(Fill {
                    name: "deviation",
                    deviation: true,
                    lower: pts(m),
                    upper: pts(&q.value),
                });
            }
            if let Some(cmp) = &q.compare {
                series.push(Line {
                    name: "compared throw",
                    points: pts(cmp),
                });
            }
            panels.push(Panel {
                title,
                x_label: "cam angle, degrees",
                y_label: unit,
                series,
                fills,
            });
        }
    }
    render_png(&panels, 2, 720, 340)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_band_is_two_sigma_with_a_floor_and_empty_bins_stay_empty() {
        let mut a = vec![None; CAM_BINS];
        let mut b = vec![None; CAM_BINS];
        a[10] = Some(10.0);
        b[10] = Some(12.0);
        a[20] = Some(100.0);
        b[20] = Some(100.0);
        let (m, lo, hi) = reference(&[a, b]);
        assert_eq!(m[10], Some(11.0));
        let sigma = 2.0f64.sqrt();
        assert!((hi[10].expect("band") - (11.0 + (2.0 * sigma).max(5.0))).abs() < 1e-12);
        // Identical throws: the floor, 5 % of the peak (100).
        assert_eq!((lo[20], hi[20]), (Some(95.0), Some(105.0)));
        assert_eq!(m[30], None);
    }
}
