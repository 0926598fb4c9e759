//! REST API, versioned under `/api/v1`, with an OpenAPI document generated from
//! the handlers. Errors are `application/problem+json`; every change needs a
//! bearer token from the configuration (compared in constant time).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering::Relaxed};
use std::time::Instant;

use axum::extract::{Path, Query, Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use repoint_api::{BearerNumber, HealthStatus, SiteId, SwitchId, SwitchRef};
use serde::{Deserialize, Serialize};
use subtle::ConstantTimeEq;
use utoipa::{OpenApi, ToSchema};

use crate::config::{Role, SwitchRegistration};
use crate::service::{Service, now_ns};
use crate::store::ThrowRecord;
use repoint_twin_core::Channel;
use repoint_twin_core::TwinStatus;

pub struct AppState {
    pub service: Arc<Service>,
    pub ready: AtomicBool,
    /// The fleet this instance is one of, once joined.
    pub fleet: std::sync::OnceLock<Arc<crate::fleet::Fleet>>,
}

type St = State<Arc<AppState>>;

/// RFC 9457 problem details.
#[derive(Debug, Serialize, ToSchema)]
pub struct Problem {
    #[serde(rename = "type")]
    pub kind: String,
    pub title: String,
    pub status: u16,
    pub detail: String,
}

pub(crate) fn problem(status: StatusCode, title: &str, detail: impl Into<String>) -> Response {
    let body = Problem {
        kind: "about:blank".into(),
        title: title.into(),
        status: status.as_u16(),
        detail: detail.into(),
    };
    let mut r = (status, Json(body)).into_response();
    r.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/problem+json"),
    );
    r
}

/// An internal failure: logged here, once; the client is told only that it
/// happened (internals, SQL among them, are never sent).
pub(crate) fn internal(title: &str, e: &impl std::fmt::Display) -> Response {
    tracing::error!("{title}: {e}");
    problem(
        StatusCode::INTERNAL_SERVER_ERROR,
        title,
        "an internal error; see the service log",
    )
}

fn store_failed(e: &impl std::fmt::Display) -> Response {
    internal("store error", e)
}

/// The switch's bearer count if it is hosted, `None` if it is known only to the
/// store (decommissioned: its history kept); 404 if neither.
async fn known(st: &AppState, sw: &SwitchRef) -> Result<Option<usize>, Response> {
    if let Some(h) = st.service.registry.read().await.get(sw) {
        return Ok(Some(h.switch.bearers.len()));
    }
    match st.service.store.is_known(&sw.site, &sw.switch).await {
        Ok(true) => Ok(None),
        Ok(false) => Err(not_found(sw)),
        Err(e) => Err(store_failed(&e)),
    }
}

/// A query value outside its range, named.
fn out_of_range(field: &str, reason: String) -> Response {
    problem(StatusCode::BAD_REQUEST, "invalid query", format!("`{field}`: {reason}"))
}

fn not_found(sw: &SwitchRef) -> Response {
    problem(
        StatusCode::NOT_FOUND,
        "unknown switch",
        format!("no switch {sw} is hosted here"),
    )
}

/// The switch a request's path names. Ids that are no ids name no switch (404,
/// saying why), so handlers only ever see valid ones.
fn switch_at(site: &str, switch: &str) -> Result<SwitchRef, Response> {
    match (SiteId::new(site), SwitchId::new(switch)) {
        (Ok(site), Ok(switch)) => Ok(SwitchRef::new(site, switch)),
        (Err(e), _) | (_, Err(e)) => Err(problem(
            StatusCode::NOT_FOUND,
            "unknown switch",
            format!("no switch {site}/{switch} is hosted here: `{}` {}", e.field, e.detail),
        )),
    }
}

#[derive(Serialize, ToSchema)]
pub struct SwitchSummary {
    #[schema(value_type = String)]
    pub site: SiteId,
    #[schema(value_type = String)]
    pub switch: SwitchId,
    pub preset: Option<String>,
    pub bearers: usize,
    /// `ok`, `degraded`, `fault`, `learning` (baseline incomplete) or `unknown`
    /// (no telemetry yet), as `.../health` says.
    #[schema(value_type = String)]
    pub health: HealthStatus,
    #[schema(value_type = String)]
    pub position: repoint_plant::LockState,
    pub in_throw: bool,
    pub throws: u64,
    /// Seconds since the service last received telemetry for the switch, by its
    /// own clock (whatever the switch's clock says), if any.
    pub staleness_s: Option<f64>,
}

#[derive(Serialize, ToSchema)]
pub struct SwitchDetail {
    pub registration: SwitchRegistration,
    pub status: TwinStatus,
}

#[derive(Serialize, ToSchema)]
pub struct Health {
    #[schema(value_type = String)]
    pub site: SiteId,
    #[schema(value_type = String)]
    pub switch: SwitchId,
    /// `ok`, `degraded`, `fault`; `learning` while nothing is wrong but the
    /// baseline is incomplete; `unknown` before any telemetry. The worst of the
    /// condition causes and the data-quality findings.
    #[schema(value_type = String)]
    pub status: HealthStatus,
    /// Condition causes from the estimator, each with its severity, bearer, evidence
    /// (estimate, baseline, threshold, trend) and confidence.
    #[schema(value_type = Vec<Object>)]
    pub causes: Vec<repoint_estimator::Cause>,
    /// Data-quality findings, e.g. "bearer 2: 1500 of 120000 samples missing
    /// in the last 2 min".
    pub data_quality: Vec<String>,
    /// Healthy throws learnt into the baseline, and how many it needs.
    pub baseline_throws: u32,
    pub baseline_needed: u32,
    pub twin: TwinStatus,
}

/// The switch as its twin found it against its definition.
#[derive(Serialize, ToSchema)]
pub struct CalibrationResponse {
    #[schema(value_type = String)]
    pub site: SiteId,
    #[schema(value_type = String)]
    pub switch: SwitchId,
    /// Calibrated once the baseline is learnt (`baseline_throws` of
    /// `baseline_needed`); maintenance starts it again.
    pub calibrated: bool,
    pub baseline_throws: u32,
    pub baseline_needed: u32,
    /// Per bearer and quantity: the definition's value, the calibrated one, its
    /// 1 σ and the healthy throws it rests on.
    pub values: Vec<repoint_twin_core::calibration::CalibrationValue>,
}

#[derive(Serialize, ToSchema)]
pub struct Margins {
    #[schema(value_type = String)]
    pub site: SiteId,
    #[schema(value_type = String)]
    pub switch: SwitchId,
    /// The scenario the switch is in now (its working bearers), its smallest margin
    /// over the working bearers, N·m, whether it can throw in the target time, and
    /// whether its cams, once locked, put the rail's toe on its route (within
    /// 3.5 mm: a switch whose bearers stop short of the toe leaves it open).
    pub current_scenario: Option<String>,
    pub current_min_margin_nm: Option<f64>,
    /// That margin's standard uncertainty from its bearer's estimates and the
    /// switch file's tolerances in what is not estimated (`[tolerance]`), N·m
    /// (none as designed).
    pub current_min_margin_sigma_nm: Option<f64>,
    pub current_throw_in_target_time: Option<bool>,
    /// The margins' σ does not decide `current_throw_in_target_time` either way:
    /// no working bearer's margin is over 2σ below zero, and not every one is over
    /// 2σ above.
    pub current_uncertain: Option<bool>,
    pub current_sets_route: Option<bool>,
    /// Every scenario: all working, each N-1, each bearer alone. Per working bearer:
    /// the minimum over the stroke of available minus required motor torque, N·m,
    /// its σ (`sigma_nm`), the cam angle where it occurs, and both torques there;
    /// per scenario, the toe's gap to its route when locked reverse (`toe_gap_m`),
    /// `sets_route` and `uncertain`.
    #[schema(value_type = Vec<Object>)]
    pub scenarios: serde_json::Value,
    /// Where the numbers came from.
    pub provenance: Provenance,
}

#[derive(Serialize, ToSchema)]
pub struct Provenance {
    pub model_version: String,
    /// `estimated` (the synchronised model with the current estimates) or `design`
    /// (no throw judged yet: the registered parameters).
    pub source: String,
    /// Supply voltage used: the lowest last measured over the bearers, V.
    pub supply_voltage_v: f64,
    /// Per bearer, from 1: the estimates and winding temperature used.
    #[schema(value_type = Vec<Object>)]
    pub bearers: Vec<serde_json::Value>,
    /// The telemetry window the estimates rest on, UTC ns (from the start of the
    /// last judged throw to the newest sample).
    pub window_from_ns: Option<i64>,
    pub window_to_ns: Option<i64>,
}

#[derive(Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct ThrowsQuery {
    /// Most recent first, at most this many, 1 to 1000 (default 50).
    #[param(minimum = 1, maximum = 1000)]
    pub limit: Option<i64>,
}

/// A string schema allowing only `values`.
fn one_of(values: impl IntoIterator<Item = &'static str>) -> utoipa::openapi::schema::Object {
    utoipa::openapi::schema::ObjectBuilder::new()
        .schema_type(utoipa::openapi::schema::Type::String)
        .enum_values(Some(values))
        .build()
}

fn quantity_schema() -> utoipa::openapi::schema::Object {
    one_of(Channel::ALL.iter().map(|c| c.name()))
}

fn format_schema() -> utoipa::openapi::schema::Object {
    one_of(["json", "csv"])
}

#[derive(Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct HistoryQuery {
    /// A channel: terminal_voltage_v, current_a, motor_speed_rad_s,
    /// motor_angle_rad, cam_angle_rad, motor_temperature_c, gearhead_temperature_c,
    /// supply_voltage_v, drive_status, model_current_a, model_motor_speed_rad_s,
    /// model_cam_angle_rad, model_cam_torque_nm.
    #[param(schema_with = quantity_schema)]
    pub quantity: String,
    /// Bearer number, 1 to the switch's bearers (a bearer it does not have: 404).
    #[param(minimum = 1, maximum = 16)]
    pub bearer: u8,
    /// Range, UTC ns since the epoch, >= 0, from before to (default: the last
    /// hour, starting no earlier than the first data stored).
    #[param(minimum = 0)]
    pub from_ns: Option<i64>,
    #[param(minimum = 0)]
    pub to_ns: Option<i64>,
    /// Buckets to average into, 1 to 10000 (default 500).
    #[param(minimum = 1, maximum = 10000)]
    pub points: Option<i64>,
    /// `json` (default) or `csv`.
    #[param(schema_with = format_schema)]
    pub format: Option<String>,
}

/// A query value out of its range, by name.
#[derive(Debug, PartialEq)]
pub struct FieldError {
    pub field: &'static str,
    pub reason: String,
}

/// A history request whose every value is in range.
#[derive(Debug, PartialEq)]
pub struct HistoryRequest {
    pub channel: Channel,
    pub bearer: BearerNumber,
    pub from_ns: i64,
    pub to_ns: i64,
    pub points: i64,
    pub csv: bool,
}

impl HistoryQuery {
    /// Check every value (defaults: the hour before `now_ns`, 500 points, JSON);
    /// the first out of range is named. Overflow-free for any input.
    pub fn check(&self, now_ns: i64) -> Result<HistoryRequest, FieldError> {
        let bad = |field, reason| Err(FieldError { field, reason });
        let Some(channel) = Channel::from_name(&self.quantity) else {
            let names: Vec<_> = Channel::ALL.iter().map(|c| c.name()).collect();
            return bad(
                "quantity",
                format!("`{}` unknown; one of {}", self.quantity, names.join(", ")),
            );
        };
        let bearer = match BearerNumber::new(self.bearer) {
            Ok(b) => b,
            Err(e) => return bad("bearer", e.detail),
        };
        // Telemetry times are UTC ns since 1970: never negative.
        for (field, v) in [("from_ns", self.from_ns), ("to_ns", self.to_ns)] {
            if let Some(v) = v
                && v < 0
            {
                return bad(field, format!("must be >= 0 (ns since 1970), got {v}"));
            }
        }
        let to_ns = self.to_ns.unwrap_or(now_ns.max(1));
        let from_ns = self.from_ns.unwrap_or(to_ns.saturating_sub(3_600_000_000_000).max(0));
        if from_ns >= to_ns {
            return bad("from_ns", format!("must be before to_ns ({from_ns} >= {to_ns})"));
        }
        let points = self.points.unwrap_or(500);
        if !(1..=10_000).contains(&points) {
            return bad("points", format!("must be 1 to 10000, got {points}"));
        }
        let csv = match self.format.as_deref() {
            None | Some("json") => false,
            Some("csv") => true,
            Some(other) => return bad("format", format!("`{other}`: use json or csv")),
        };
        Ok(HistoryRequest {
            channel,
            bearer,
            from_ns,
            to_ns,
            points,
            csv,
        })
    }
}

/// A `limit` query value: `default` if absent, else 1 to `max`.
pub fn limit_of(v: Option<i64>, default: i64, max: i64) -> Result<i64, FieldError> {
    let limit = v.unwrap_or(default);
    if (1..=max).contains(&limit) {
        Ok(limit)
    } else {
        Err(FieldError {
            field: "limit",
            reason: format!("must be 1 to {max}, got {limit}"),
        })
    }
}

#[derive(Serialize, ToSchema)]
pub struct HistoryPoint {
    pub t_ns: i64,
    pub value: f64,
    pub samples: i64,
}

/// Silence, and a switch clock off the service's, that degrade health, s.
const STALE_S: f64 = 10.0;

/// The share of a bearer's recent samples missing that degrades health, once
/// they cover `MISSING_SUPPORT_S`: a fresh twin's first batches, one of them
/// lost while it subscribed, are no sign of a lossy link.
const MISSING_SHARE: f64 = 0.01;
const MISSING_SUPPORT_S: f64 = 10.0;

/// How long since the service last received telemetry for a twin, by its own
/// clock (a restored twin that has received none yet: since its newest sample).
fn staleness_s(s: &TwinStatus, now: i64) -> Option<f64> {
    let at = s.received.map(|r| r.at_ns).or(s.last_sample_t_ns)?;
    Some((now - at) as f64 * 1e-9)
}

/// Status and data-quality findings of a twin: the worst of its condition health
/// and the quality of its telemetry.
fn health_of(s: &TwinStatus, now: i64) -> (HealthStatus, Vec<String>) {
    let mut causes = Vec::new();
    let mut worst = s.health.status as usize;
    if s.last_sample_t_ns.is_none() {
        return (HealthStatus::Unknown, vec!["no telemetry yet".into()]);
    }
    let stale = staleness_s(s, now).unwrap_or(0.0);
    if stale > STALE_S {
        // Silent mid-throw: its position and `in_throw` are the last seen, not now.
        causes.push(if s.in_throw {
            format!("no telemetry for {stale:.0} s, since a throw was under way: where the switch stands is not known")
        } else {
            format!("no telemetry for {stale:.0} s")
        });
        worst = worst.max(1);
    }
    if let Some(r) = s.received {
        let offset_s = r.clock_offset_ns as f64 * 1e-9;
        // Behind may also be late: a store-and-forward backlog draining reads
        // the same by its newest sample; ahead cannot be.
        if offset_s > STALE_S {
            causes.push(format!("switch clock {offset_s:.0} s ahead of the service's"));
            worst = worst.max(1);
        } else if offset_s < -STALE_S {
            causes.push(format!(
                "telemetry stamped {:.0} s behind the service's clock (the switch clock behind, or a backlog arriving late)",
                -offset_s
            ));
            worst = worst.max(1);
        }
    }
    for b in &s.bearers {
        if b.drive_status == Some(repoint_api::DriveStatus::Tripped) {
            causes.push(format!("bearer {}: drive tripped", b.bearer));
            worst = 2;
        }
        // Over the recent window: an outage once over is forgotten.
        let r = &b.quality.recent;
        if r.missing_share(MISSING_SUPPORT_S)
            .is_some_and(|share| share > MISSING_SHARE)
        {
            causes.push(format!(
                "bearer {}: {} of {} samples missing in the last {}",
                b.bearer,
                r.missing,
                r.stepped + r.missing,
                if r.span_s < 120.0 {
                    format!("{:.0} s", r.span_s)
                } else {
                    format!("{:.0} min", r.span_s / 60.0)
                }
            ));
            worst = worst.max(1);
        }
    }
    let learnt = s.health.baseline_throws >= s.health.baseline_needed;
    if !learnt {
        causes.push(format!(
            "baseline {} of {} throws: wear cannot be named yet",
            s.health.baseline_throws, s.health.baseline_needed
        ));
    }
    (HealthStatus::judged(worst, learnt), causes)
}

#[utoipa::path(get, path = "/api/v1/switches", responses((status = 200, body = [SwitchSummary])))]
async fn list_switches(State(st): St) -> Json<Vec<SwitchSummary>> {
    let now = now_ns();
    let reg = st.service.registry.read().await;
    let mut out: Vec<SwitchSummary> = reg
        .values()
        .map(|h| {
            let s = h.status.borrow().clone();
            SwitchSummary {
                site: s.site.clone(),
                switch: s.switch.clone(),
                preset: h.registration.preset.clone(),
                bearers: s.bearers.len(),
                health: health_of(&s, now).0,
                position: s.position,
                in_throw: s.in_throw,
                throws: s.throws,
                staleness_s: staleness_s(&s, now),
            }
        })
        .collect();
    out.sort_by(|a, b| (&a.site, &a.switch).cmp(&(&b.site, &b.switch)));
    Json(out)
}

#[utoipa::path(post, path = "/api/v1/switches", request_body = SwitchRegistration,
    responses((status = 201, description = "hosted"), (status = 202, description = "in a fleet: stored and announced, hosted by the instance that claims its site"), (status = 401, body = Problem, content_type = "application/problem+json"),
        (status = 409, body = Problem, content_type = "application/problem+json", description = "hosted already; `replace: true` replaces it"), (status = 422, body = Problem, content_type = "application/problem+json"),
        (status = 503, body = Problem, content_type = "application/problem+json", description = "in a fleet: the site is changing hands; retry after the Retry-After seconds")),
    security(("bearer" = [])))]
async fn register(
    State(st): St,
    headers: axum::http::HeaderMap,
    body: Result<Json<SwitchRegistration>, axum::extract::rejection::JsonRejection>,
) -> Response {
    let Json(reg) = match body {
        Ok(b) => b,
        Err(e) => return problem(e.status(), "invalid registration", e.body_text()),
    };
    // In a fleet, a site owned elsewhere registers there, once: a request another
    // instance sent here is answered here, unless this instance sees another
    // owner (views crossed, or it gave the site up); that request, and any
    // while the site is changing hands here, is told to retry.
    let forwarded = headers.contains_key(crate::fleet::forward::FORWARDED);
    if let Some(fleet) = st.fleet.get() {
        let owner = fleet.owner_of(&reg.site);
        if fleet.mid_handover(&reg.site) || (forwarded && matches!(owner, crate::fleet::Owner::There(_))) {
            return crate::fleet::forward::no_owner(&reg.site);
        }
        if let crate::fleet::Owner::There(owner) = owner {
            let body = match serde_json::to_vec(&reg) {
                Ok(b) => b,
                Err(e) => return internal("registration not encoded", &e),
            };
            let auth = headers
                .get(header::AUTHORIZATION)
                .and_then(|v| v.to_str().ok())
                .map(String::from);
            return crate::fleet::forward::forward_json(
                fleet,
                &owner,
                axum::http::Method::POST,
                "/api/v1/switches",
                auth,
                body,
            )
            .await;
        }
    }
    let exists = st.service.registry.read().await.contains_key(&reg.id());
    if exists && !reg.replace {
        return problem(
            StatusCode::CONFLICT,
            "switch exists",
            format!(
                "{}/{} is hosted already; send \"replace\": true to replace it",
                reg.site, reg.switch
            ),
        );
    }
    let (here, site) = (st.service.serves(&reg.site), reg.site.clone());
    match st.service.register(reg).await {
        Ok(()) if here => StatusCode::CREATED.into_response(),
        Ok(()) if st.fleet.get().is_some() => {
            // Its site is in this instance's election now, too.
            if let Some(f) = st.fleet.get() {
                f.hear_of(&site);
            }
            StatusCode::ACCEPTED.into_response()
        }
        // Stored and announced; hosted by the instance that claims the site.
        Ok(()) => StatusCode::ACCEPTED.into_response(),
        Err(crate::ServeError::Registration(e)) => {
            problem(StatusCode::UNPROCESSABLE_ENTITY, "invalid registration", e.to_string())
        }
        Err(e) => internal("registration failed", &e),
    }
}

#[utoipa::path(get, path = "/api/v1/switches/{site}/{switch}", responses((status = 200, body = SwitchDetail), (status = 404, body = Problem, content_type = "application/problem+json")))]
async fn get_switch(State(st): St, Path((site, switch)): Path<(String, String)>) -> Response {
    let sw = match switch_at(&site, &switch) {
        Ok(s) => s,
        Err(r) => return r,
    };
    let reg = st.service.registry.read().await;
    match reg.get(&sw) {
        Some(h) => Json(SwitchDetail {
            registration: h.registration.clone(),
            status: h.status.borrow().clone(),
        })
        .into_response(),
        None => not_found(&sw),
    }
}

#[utoipa::path(delete, path = "/api/v1/switches/{site}/{switch}",
    responses((status = 204, description = "decommissioned; history kept"), (status = 401, body = Problem, content_type = "application/problem+json"), (status = 404, body = Problem, content_type = "application/problem+json")),
    security(("bearer" = [])))]
async fn decommission(State(st): St, Path((site, switch)): Path<(String, String)>) -> Response {
    let sw = match switch_at(&site, &switch) {
        Ok(s) => s,
        Err(r) => return r,
    };
    match st.service.decommission(&sw).await {
        Ok(true) => StatusCode::NO_CONTENT.into_response(),
        Ok(false) => not_found(&sw),
        Err(e) => store_failed(&e),
    }
}

#[utoipa::path(get, path = "/api/v1/switches/{site}/{switch}/health", responses((status = 200, body = Health), (status = 404, body = Problem, content_type = "application/problem+json")))]
async fn health(State(st): St, Path((site, switch)): Path<(String, String)>) -> Response {
    let sw = match switch_at(&site, &switch) {
        Ok(s) => s,
        Err(r) => return r,
    };
    let reg = st.service.registry.read().await;
    let Some(h) = reg.get(&sw) else {
        return not_found(&sw);
    };
    let twin = h.status.borrow().clone();
    let (mut status, mut data_quality) = health_of(&twin, now_ns());
    if let Some(why) = store_quality(&st.service.metrics.store, now_ns()) {
        data_quality.push(why);
        status = status.max(HealthStatus::Degraded);
    }
    Json(Health {
        site: sw.site,
        switch: sw.switch,
        status,
        causes: twin.health.causes.clone(),
        data_quality,
        baseline_throws: twin.health.baseline_throws,
        baseline_needed: twin.health.baseline_needed,
        twin,
    })
    .into_response()
}

#[utoipa::path(get, path = "/api/v1/switches/{site}/{switch}/calibration", responses((status = 200, body = CalibrationResponse), (status = 404, body = Problem, content_type = "application/problem+json")))]
async fn calibration(State(st): St, Path((site, switch)): Path<(String, String)>) -> Response {
    let sw = match switch_at(&site, &switch) {
        Ok(s) => s,
        Err(r) => return r,
    };
    let twin = {
        let reg = st.service.registry.read().await;
        match reg.get(&sw) {
            Some(h) => h.status.borrow().clone(),
            None => return not_found(&sw),
        }
    };
    Json(CalibrationResponse {
        site: sw.site,
        switch: sw.switch,
        calibrated: !twin.calibration.is_empty(),
        baseline_throws: twin.health.baseline_throws,
        baseline_needed: twin.health.baseline_needed,
        values: twin.calibration,
    })
    .into_response()
}

#[utoipa::path(get, path = "/api/v1/switches/{site}/{switch}/margins", responses((status = 200, body = Margins), (status = 404, body = Problem, content_type = "application/problem+json")))]
async fn margins(State(st): St, Path((site, switch)): Path<(String, String)>) -> Response {
    let id = match switch_at(&site, &switch) {
        Ok(s) => s,
        Err(r) => return r,
    };
    let (sw, twin) = {
        let reg = st.service.registry.read().await;
        match reg.get(&id) {
            Some(h) => (h.switch.clone(), h.status.borrow().clone()),
            None => return not_found(&id),
        }
    };
    match repoint_twin_core::margins::live(&sw, &twin) {
        Ok(repoint_twin_core::margins::Live {
            at,
            found,
            scenarios: m,
            estimated,
        }) => {
            let working: Vec<usize> = twin
                .bearers
                .iter()
                .filter(|b| b.working)
                .map(|b| usize::from(b.bearer.get()))
                .collect();
            let current = m.iter().find(|s| s.scenario.working == working);
            let smallest = current.and_then(|c| {
                c.bearers
                    .iter()
                    .min_by(|a, b| a.min_margin_nm.total_cmp(&b.min_margin_nm))
            });
            Json(Margins {
                site: id.site.clone(),
                switch: id.switch.clone(),
                current_scenario: current.map(|c| c.scenario.name.clone()),
                current_min_margin_nm: smallest.map(|b| b.min_margin_nm),
                current_min_margin_sigma_nm: smallest.and_then(|b| b.sigma_nm),
                current_throw_in_target_time: current.map(|c| c.throw_in_target_time),
                current_uncertain: current.map(|c| c.uncertain),
                current_sets_route: current.map(|c| c.sets_route),
                scenarios: match serde_json::to_value(&m) {
                    Ok(v) => v,
                    Err(e) => return internal("model error", &e),
                },
                provenance: Provenance {
                    model_version: format!("repoint-plant {}", env!("CARGO_PKG_VERSION")),
                    source: if estimated { "estimated" } else { "design" }.into(),
                    supply_voltage_v: at.supply_voltage_v,
                    bearers: found
                        .iter()
                        .enumerate()
                        .map(|(b, f)| {
                            serde_json::json!({
                                "bearer": b + 1,
                                "friction_factor": f.condition.friction_factor,
                                "resistance_factor": f.condition.resistance_factor,
                                "load_factor": f.load_factor,
                                "winding_temperature_c": f.winding_temperature_c,
                            })
                        })
                        .collect(),
                    window_from_ns: twin.estimates_since_ns,
                    window_to_ns: twin.last_sample_t_ns,
                },
            })
            .into_response()
        }
        Err(e) => internal("model error", &e),
    }
}

#[utoipa::path(get, path = "/api/v1/switches/{site}/{switch}/throws", params(ThrowsQuery), responses((status = 200, body = [ThrowRecord])))]
async fn throws(State(st): St, Path((site, switch)): Path<(String, String)>, Query(q): Query<ThrowsQuery>) -> Response {
    let sw = match switch_at(&site, &switch) {
        Ok(s) => s,
        Err(r) => return r,
    };
    if let Err(r) = known(&st, &sw).await {
        return r;
    }
    let limit = match limit_of(q.limit, 50, 1000) {
        Ok(l) => l,
        Err(e) => return out_of_range(e.field, e.reason),
    };
    match st.service.store.throws(&sw.site, &sw.switch, limit).await {
        Ok(t) => Json(t).into_response(),
        Err(e) => store_failed(&e),
    }
}

fn curves_format_schema() -> utoipa::openapi::schema::Object {
    one_of(["json", "csv", "png"])
}

#[derive(Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct CurvesQuery {
    /// `json` (default), `csv` (`bearer,against,x,quantity,value`) or `png` (a plot).
    #[param(schema_with = curves_format_schema)]
    pub format: Option<String>,
    /// Another throw of this switch to overlay (its id).
    #[param(minimum = 1)]
    pub compare: Option<i64>,
}

#[utoipa::path(get, path = "/api/v1/switches/{site}/{switch}/throws/{id}/curves", params(CurvesQuery),
    responses((status = 200, description = "every bearer's measured and model curves against time and cam angle, \
        with the reference curve from the switch's baseline and the deviation from it",
        content((crate::curves::ThrowCurves = "application/json"), (String = "text/csv"), (Vec<u8> = "image/png")))))]
async fn throw_curves(
    State(st): St,
    Path((site, switch, id)): Path<(String, String, i64)>,
    q: Result<Query<CurvesQuery>, axum::extract::rejection::QueryRejection>,
) -> Response {
    let sw = match switch_at(&site, &switch) {
        Ok(s) => s,
        Err(r) => return r,
    };
    let Query(q) = match q {
        Ok(q) => q,
        Err(e) => return problem(StatusCode::BAD_REQUEST, "invalid query", e.body_text()),
    };
    let format = q.format.as_deref().unwrap_or("json");
    if !matches!(format, "json" | "csv" | "png") {
        return out_of_range("format", format!("`{format}`: use json, csv or png"));
    }
    if let Err(r) = known(&st, &sw).await {
        return r;
    }
    let c = match crate::curves::load(&st.service.store, &sw, id, q.compare).await {
        Ok(c) => c,
        Err(e @ crate::curves::CurvesError::NotRecorded { .. }) => {
            return problem(StatusCode::NOT_FOUND, "unknown throw", e.to_string());
        }
        Err(crate::curves::CurvesError::Store(e)) => return store_failed(&e),
    };
    match format {
        "csv" => ([(header::CONTENT_TYPE, "text/csv")], crate::curves::csv(&c)).into_response(),
        "png" => match crate::curves::png(&c) {
            Ok(png) => ([(header::CONTENT_TYPE, "image/png")], png).into_response(),
            Err(e) => problem(StatusCode::SERVICE_UNAVAILABLE, "plot not drawn", e.to_string()),
        },
        _ => Json(c).into_response(),
    }
}

#[utoipa::path(get, path = "/api/v1/switches/{site}/{switch}/history", params(HistoryQuery),
    responses((status = 200, description = "JSON, or CSV (`t_ns,<quantity>,samples`) with format=csv",
        content((Vec<HistoryPoint> = "application/json"), (String = "text/csv")))))]
async fn history(
    State(st): St,
    Path((site, switch)): Path<(String, String)>,
    q: Result<Query<HistoryQuery>, axum::extract::rejection::QueryRejection>,
) -> Response {
    let sw = match switch_at(&site, &switch) {
        Ok(s) => s,
        Err(r) => return r,
    };
    let Query(q) = match q {
        Ok(q) => q,
        Err(e) => return problem(StatusCode::BAD_REQUEST, "invalid query", e.body_text()),
    };
    let r = match q.check(now_ns()) {
        Ok(r) => r,
        Err(e) => return out_of_range(e.field, e.reason),
    };
    let bearers = match known(&st, &sw).await {
        Ok(b) => b,
        Err(r) => return r,
    };
    if let Some(n) = bearers
        && r.bearer.index() >= n
    {
        return problem(
            StatusCode::NOT_FOUND,
            "unknown bearer",
            format!("`bearer`: {sw} has bearers 1 to {n}, not {}", r.bearer),
        );
    }
    let (mut from, to, points, column) = (r.from_ns, r.to_ns, r.points, r.channel);
    // Without `from_ns`, the hour before `to_ns`, but no earlier than the first
    // data: a switch heard for two minutes shows its two minutes in `points`
    // buckets, not one bucket of an hour mostly empty.
    if q.from_ns.is_none() {
        match st.service.store.first_stored_ns(&sw.site, &sw.switch, r.bearer).await {
            Ok(Some(first)) if first > from && first < to => from = first,
            Ok(_) => {}
            Err(e) => return store_failed(&e),
        }
    }
    let rows = match st
        .service
        .store
        .history(&sw.site, &sw.switch, r.bearer, column, from, to, points)
        .await
    {
        Ok(r) => r,
        Err(e) => return store_failed(&e),
    };
    match r.csv {
        true => {
            let mut csv = format!("t_ns,{},samples\n", q.quantity);
            for (t, v, n) in rows {
                csv.push_str(&format!("{t},{v},{n}\n"));
            }
            ([(header::CONTENT_TYPE, "text/csv")], csv).into_response()
        }
        false => Json(
            rows.into_iter()
                .map(|(t_ns, value, samples)| HistoryPoint { t_ns, value, samples })
                .collect::<Vec<_>>(),
        )
        .into_response(),
    }
}

#[derive(Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct AlarmsQuery {
    /// Only alarms not cleared (default false).
    pub open: Option<bool>,
    /// Most recent first, at most this many (default 200, at most 1000).
    #[param(minimum = 1, maximum = 1000)]
    pub limit: Option<i64>,
}

#[derive(Serialize, ToSchema)]
pub struct AlarmView {
    #[schema(value_type = String)]
    pub site: SiteId,
    #[schema(value_type = String)]
    pub switch: SwitchId,
    #[serde(flatten)]
    #[schema(value_type = Object)]
    pub alarm: repoint_api::Alarm,
}

async fn alarms_of(st: &AppState, switch: Option<&SwitchRef>, q: &AlarmsQuery) -> Response {
    let limit = match limit_of(q.limit, 200, 1000) {
        Ok(l) => l,
        Err(e) => return out_of_range(e.field, e.reason),
    };
    // In a fleet, the alarms of a site owned elsewhere are its owner's to tell
    // (this store may hold an older copy of them).
    let sites = st.fleet.get().map(|f| f.owned_elsewhere());
    match st
        .service
        .store
        .alarms(switch, sites.as_deref(), q.open.unwrap_or(false), limit)
        .await
    {
        Ok(rows) => Json(
            rows.into_iter()
                .map(|(site, switch, alarm)| AlarmView { site, switch, alarm })
                .collect::<Vec<_>>(),
        )
        .into_response(),
        Err(e) => store_failed(&e),
    }
}

/// Alarms of every switch: raised, acknowledged, cleared.
#[utoipa::path(get, path = "/api/v1/alarms", params(AlarmsQuery), responses((status = 200, body = [AlarmView])))]
async fn alarms(State(st): St, Query(q): Query<AlarmsQuery>) -> Response {
    alarms_of(&st, None, &q).await
}

#[utoipa::path(get, path = "/api/v1/switches/{site}/{switch}/alarms", params(AlarmsQuery), responses((status = 200, body = [AlarmView])))]
async fn switch_alarms(
    State(st): St,
    Path((site, switch)): Path<(String, String)>,
    Query(q): Query<AlarmsQuery>,
) -> Response {
    let sw = match switch_at(&site, &switch) {
        Ok(s) => s,
        Err(r) => return r,
    };
    if let Err(r) = known(&st, &sw).await {
        return r;
    }
    alarms_of(&st, Some(&sw), &q).await
}

#[utoipa::path(post, path = "/api/v1/switches/{site}/{switch}/alarms/{id}/acknowledge",
    responses((status = 200, body = AlarmView), (status = 401, body = Problem, content_type = "application/problem+json"), (status = 404, body = Problem, content_type = "application/problem+json")),
    security(("bearer" = [])))]
async fn acknowledge(State(st): St, Path((site, switch, id)): Path<(String, String, i64)>) -> Response {
    let sw = match switch_at(&site, &switch) {
        Ok(s) => s,
        Err(r) => return r,
    };
    match st.service.acknowledge(&sw, id).await {
        Ok(Some(alarm)) => Json(AlarmView {
            site: sw.site,
            switch: sw.switch,
            alarm,
        })
        .into_response(),
        Ok(None) => problem(
            StatusCode::NOT_FOUND,
            "unknown alarm",
            format!("{sw} has no alarm {id}"),
        ),
        Err(e) => store_failed(&e),
    }
}

#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct MaintenanceRecord {
    /// What was done, e.g. "rack re-greased on bearer 2".
    pub note: String,
}

/// Record maintenance: the twin learns its baseline again from the next healthy throws.
#[utoipa::path(post, path = "/api/v1/switches/{site}/{switch}/maintenance", request_body = MaintenanceRecord,
    responses((status = 202, description = "recorded; baseline being learnt again"), (status = 401, body = Problem, content_type = "application/problem+json"),
        (status = 404, body = Problem, content_type = "application/problem+json"), (status = 422, body = Problem, content_type = "application/problem+json")),
    security(("bearer" = [])))]
async fn maintenance(
    State(st): St,
    Path((site, switch)): Path<(String, String)>,
    body: Result<Json<MaintenanceRecord>, axum::extract::rejection::JsonRejection>,
) -> Response {
    let sw = match switch_at(&site, &switch) {
        Ok(s) => s,
        Err(r) => return r,
    };
    let Json(rec) = match body {
        Ok(b) => b,
        Err(e) => {
            return problem(e.status(), "invalid maintenance record", e.body_text());
        }
    };
    if rec.note.len() > 2000 {
        return problem(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid maintenance record",
            "`note`: at most 2000 bytes",
        );
    }
    match st.service.record_maintenance(&sw, &rec.note).await {
        Ok(true) => StatusCode::ACCEPTED.into_response(),
        Ok(false) => not_found(&sw),
        Err(e) => store_failed(&e),
    }
}

/// The fleet as this instance sees it: instances, their liveliness, the sites each owns.
#[utoipa::path(get, path = "/api/v1/fleet", responses((status = 200, body = crate::fleet::FleetView), (status = 404, body = Problem, content_type = "application/problem+json", description = "not in a fleet")))]
async fn fleet_view(State(st): St) -> Response {
    match st.fleet.get() {
        Some(f) => Json(f.view()).into_response(),
        None => problem(
            StatusCode::NOT_FOUND,
            "not in a fleet",
            "this instance runs alone (fleet.instance is not set)",
        ),
    }
}

async fn livez() -> &'static str {
    "ok"
}

/// Ready: started, and the store writes (while it cannot, history is only held).
async fn readyz(State(st): St) -> Response {
    if !st.ready.load(Relaxed) {
        return problem(StatusCode::SERVICE_UNAVAILABLE, "starting", "not ready yet");
    }
    match store_quality(&st.service.metrics.store, now_ns()) {
        None => "ready".into_response(),
        Some(why) => problem(StatusCode::SERVICE_UNAVAILABLE, "store cannot write", why),
    }
}

/// What a store that cannot write means for the data, in words; `None` if it writes.
fn store_quality(h: &crate::metrics::StoreHealth, now: i64) -> Option<String> {
    let f = h.failure()?;
    Some(format!(
        "history not stored for {:.0} s ({}): {} rows waiting, {} lost",
        (now - f.since_ns).max(0) as f64 * 1e-9,
        f.fault.as_str(),
        h.backlog_rows.load(Relaxed),
        h.rows_lost()
    ))
}

async fn metrics(State(st): St) -> Response {
    let mut twins = crate::metrics::TwinTotals::default();
    for h in st.service.registry.read().await.values() {
        let status = h.status.borrow();
        for b in &status.bearers {
            twins.add(&b.quality);
        }
        twins.steps_outside_validity += status.steps_outside_validity;
    }
    let view_dropped = st.service.view.as_ref().map(|v| v.dropped());
    (
        [(header::CONTENT_TYPE, "text/plain; version=0.0.4")],
        st.service.metrics.render(now_ns(), view_dropped, &twins),
    )
        .into_response()
}

struct BearerAuth;

impl utoipa::Modify for BearerAuth {
    fn modify(&self, api: &mut utoipa::openapi::OpenApi) {
        use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
        let c = api.components.get_or_insert_with(Default::default);
        c.add_security_scheme(
            "bearer",
            SecurityScheme::Http(HttpBuilder::new().scheme(HttpAuthScheme::Bearer).build()),
        );
    }
}

#[derive(OpenApi)]
#[openapi(
    info(title = "repoint-twin", description = "Digital twins of Repoint track switches: status, health, torque margins, throws, history."),
    paths(list_switches, register, get_switch, decommission, health, calibration, margins, throws, throw_curves, history, alarms, switch_alarms,
        acknowledge, maintenance, fleet_view),
    components(schemas(Problem, SwitchSummary, SwitchDetail, Health, CalibrationResponse, Margins, Provenance, HistoryPoint, SwitchRegistration,
        ThrowRecord, crate::curves::ThrowCurves, TwinStatus, AlarmView, MaintenanceRecord,
        crate::fleet::FleetView, crate::fleet::InstanceView, crate::fleet::SiteView)),
    modifiers(&BearerAuth)
)]
pub struct ApiDoc;

/// The document as this server runs: the errors every operation can give, and
/// reads marked as needing a token when they do.
async fn openapi(State(st): St) -> Response {
    let mut doc = ApiDoc::openapi();
    document_errors(&mut doc, st.service.config.read_needs_token);
    Json(doc).into_response()
}

/// Add the problem responses the layers give to every operation: 400 (query or
/// path), 414, 500 everywhere; 404 where a switch is named; 401 and 403 where a
/// token is needed; 413, 415 and 422 where a body is read.
fn document_errors(doc: &mut utoipa::openapi::OpenApi, reads_need_token: bool) {
    use utoipa::openapi::path::{HttpMethod, Operation};
    use utoipa::openapi::{Content, Ref, ResponseBuilder, security::SecurityRequirement};
    let problem = |what: &str| {
        ResponseBuilder::new()
            .description(what)
            .content(
                "application/problem+json",
                Content::new(Some(Ref::from_schema_name("Problem"))),
            )
            .build()
    };
    let add = |op: &mut Operation, code: u16, what: &str| {
        op.responses
            .responses
            .entry(code.to_string())
            .or_insert_with(|| problem(what).into());
    };
    for (path, item) in doc.paths.paths.iter_mut() {
        for (method, op) in [
            (HttpMethod::Get, item.get.as_mut()),
            (HttpMethod::Post, item.post.as_mut()),
            (HttpMethod::Delete, item.delete.as_mut()),
        ] {
            let Some(op) = op else { continue };
            add(op, 400, "a query or path value that is not valid, the field named");
            add(op, 414, "request target too long");
            add(op, 500, "an internal error (details only in the service log)");
            if path.contains("{switch}") {
                add(op, 404, "no such switch (or alarm)");
            }
            if method == HttpMethod::Get && reads_need_token {
                op.security = Some(vec![SecurityRequirement::new("bearer", Vec::<String>::new())]);
            }
            if op.security.is_some() {
                add(op, 401, "no valid bearer token");
                add(op, 403, "the token's role may not do this");
            }
            if op.request_body.is_some() {
                add(op, 413, "body over 1 MiB");
                add(op, 415, "body not application/json");
                add(op, 422, "body not valid, the field named");
            }
        }
    }
}

/// The role of the bearer token given, if it is one of ours. Every configured
/// token is compared, in constant time, so timing tells nothing of which.
fn role_of(st: &AppState, req: &Request) -> Option<Role> {
    let given = req
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))?;
    st.service.config.auth_tokens.iter().fold(None, |found, t| {
        let hit = bool::from(t.token().as_bytes().ct_eq(given.as_bytes()));
        if hit { found.max(Some(t.role())) } else { found }
    })
}

/// Lets a request through if its token's role is at least `needed`: 401 without
/// a valid token, 403 with one of too low a role.
async fn authorise(State((st, needed)): State<(Arc<AppState>, Role)>, req: Request, next: Next) -> Response {
    match role_of(&st, &req) {
        Some(r) if r >= needed => next.run(req).await,
        Some(r) => problem(
            StatusCode::FORBIDDEN,
            "forbidden",
            format!(
                "this needs a token of role `{}`; the one given is `{}`",
                needed.as_str(),
                r.as_str()
            ),
        ),
        None => {
            let mut r = problem(
                StatusCode::UNAUTHORIZED,
                "unauthorised",
                format!("a valid bearer token of role `{}` or above is needed", needed.as_str()),
            );
            r.headers_mut()
                .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
            r
        }
    }
}

/// Longest request target served, bytes (hyper itself refuses over 64 KiB, bodiless).
const MAX_URI_BYTES: usize = 8192;

async fn uri_limit(req: Request, next: Next) -> Response {
    let n = req.uri().path_and_query().map_or(0, |p| p.as_str().len());
    if n > MAX_URI_BYTES {
        return problem(
            StatusCode::URI_TOO_LONG,
            "request target too long",
            format!("{n} bytes; at most {MAX_URI_BYTES}"),
        );
    }
    next.run(req).await
}

/// The one error layer: any error response not already a problem (the
/// framework's own rejections: 400, 405, 413, 415, 422) becomes one, its text the
/// detail, its headers (Allow, WWW-Authenticate) kept.
async fn as_problem(r: Response) -> Response {
    let status = r.status();
    let is_problem = r
        .headers()
        .get(header::CONTENT_TYPE)
        .is_some_and(|v| v.as_bytes().starts_with(b"application/problem+json"));
    if is_problem || !(status.is_client_error() || status.is_server_error()) {
        return r;
    }
    let (parts, body) = r.into_parts();
    let text = axum::body::to_bytes(body, 4096)
        .await
        .map(|b| String::from_utf8_lossy(&b).trim().to_string())
        .unwrap_or_default();
    let reason = status.canonical_reason().unwrap_or("error");
    let mut p = problem(status, reason, if text.is_empty() { reason.to_string() } else { text });
    for (k, v) in &parts.headers {
        if k != header::CONTENT_TYPE && k != header::CONTENT_LENGTH {
            p.headers_mut().insert(k.clone(), v.clone());
        }
    }
    p
}

async fn timing(State(st): St, req: Request, next: Next) -> Response {
    let began = Instant::now();
    let r = next.run(req).await;
    st.service.metrics.observe_http(began.elapsed().as_secs_f64());
    r
}

/// The REST router; with `fleet`, requests about switches of sites owned
/// elsewhere are answered there (`crate::fleet::forward`).
pub fn router(state: Arc<AppState>, fleet: Option<Arc<crate::fleet::Fleet>>) -> Router {
    let needs = |role: Role| middleware::from_fn_with_state((state.clone(), role), authorise);
    let admin = Router::new()
        .route("/api/v1/switches", axum::routing::post(register))
        .route("/api/v1/switches/{site}/{switch}", axum::routing::delete(decommission))
        .route_layer(needs(Role::Admin));
    let operate = Router::new()
        .route(
            "/api/v1/switches/{site}/{switch}/alarms/{id}/acknowledge",
            axum::routing::post(acknowledge),
        )
        .route(
            "/api/v1/switches/{site}/{switch}/maintenance",
            axum::routing::post(maintenance),
        )
        .route_layer(needs(Role::Operate));
    let mut reads = Router::new()
        .route("/api/v1/switches", get(list_switches))
        .route("/api/v1/switches/{site}/{switch}", get(get_switch))
        .route("/api/v1/switches/{site}/{switch}/health", get(health))
        .route("/api/v1/switches/{site}/{switch}/calibration", get(calibration))
        .route("/api/v1/switches/{site}/{switch}/margins", get(margins))
        .route("/api/v1/switches/{site}/{switch}/throws", get(throws))
        .route("/api/v1/switches/{site}/{switch}/throws/{id}/curves", get(throw_curves))
        .route("/api/v1/switches/{site}/{switch}/history", get(history))
        .route("/api/v1/alarms", get(alarms))
        .route("/api/v1/fleet", get(fleet_view))
        .route("/api/v1/switches/{site}/{switch}/alarms", get(switch_alarms))
        .route("/metrics", get(metrics));
    if state.service.config.read_needs_token {
        reads = reads.route_layer(needs(Role::Read));
    }
    let mut app = Router::new()
        .route("/api/v1/openapi.json", get(openapi))
        .route("/livez", get(livez))
        .route("/readyz", get(readyz))
        .merge(reads)
        .merge(admin)
        .merge(operate)
        .fallback(|| async {
            problem(
                StatusCode::NOT_FOUND,
                "not found",
                "no such endpoint; see /api/v1/openapi.json",
            )
        });
    if let Some(f) = fleet {
        app = app.layer(middleware::from_fn_with_state(f, crate::fleet::forward::route));
    }
    app.layer(axum::extract::DefaultBodyLimit::max(MAX_BODY_BYTES))
        .layer(tower_http::limit::RequestBodyLimitLayer::new(MAX_BODY_BYTES))
        .layer(middleware::from_fn(uri_limit))
        // A handler that panics is a bug: answered 500 (a problem, below), logged.
        .layer(tower_http::catch_panic::CatchPanicLayer::custom(|_| {
            tracing::error!("a REST handler panicked");
            StatusCode::INTERNAL_SERVER_ERROR.into_response()
        }))
        .layer(middleware::map_response(as_problem))
        .layer(middleware::from_fn_with_state(state.clone(), timing))
        .with_state(state)
}

/// Largest request body, bytes (a registration with full parameters is ~10 kB).
const MAX_BODY_BYTES: usize = 1 << 20;

#[cfg(test)]
mod tests {
    use repoint_api::{Sample, TelemetryBatch};
    use repoint_twin_core::{Twin, TwinConfig, TwinOutput};

    use super::*;

    const S: i64 = 1_000_000_000;
    const T0: i64 = 1_700_000_000 * S;

    /// A case-study twin fed `secs` of a switch at rest at 100 Hz from `from_s`,
    /// bearer 2 losing every `lose_every`th sample (0: none), each batch
    /// received `late_s` after its newest sample's stamp by the service's clock.
    fn feed(twin: &mut Twin, from_s: i64, secs: i64, lose_every: i64, late_s: i64) -> i64 {
        feed_moving(twin, from_s, secs, lose_every, late_s, |_| {})
    }

    /// `feed`, each sample as `edit` leaves it.
    fn feed_moving(
        twin: &mut Twin,
        from_s: i64,
        secs: i64,
        lose_every: i64,
        late_s: i64,
        edit: impl Fn(&mut Sample),
    ) -> i64 {
        let mut out = TwinOutput::default();
        let period = S / 100;
        let mut now = 0;
        for k in (from_s * 100..(from_s + secs) * 100).step_by(10) {
            for bearer in BearerNumber::first(3) {
                let samples: Vec<Sample> = (k..k + 10)
                    .filter(|i| !(bearer == 2 && lose_every > 0 && i % lose_every == 0))
                    .map(|i| {
                        let mut s = Sample::at_rest(i as u64 + 1, T0 + i * period, 110.0);
                        edit(&mut s);
                        s
                    })
                    .collect();
                let Some(last) = samples.last() else { continue };
                now = last.t_ns + late_s * S;
                let batch = TelemetryBatch {
                    version: repoint_api::VERSION,
                    site: SiteId::new("site-1").expect("valid"),
                    switch: SwitchId::new("sw-001").expect("valid"),
                    bearer,
                    samples,
                };
                twin.received(&batch, now);
                twin.ingest(&batch, &mut out).expect("a bearer of the switch");
                out = TwinOutput::default();
            }
        }
        now
    }

    fn twin() -> Twin {
        let cfg = TwinConfig {
            sample_rate_hz: 100.0,
            ..TwinConfig::default()
        };
        Twin::new(
            &"site-1/sw-001".parse().expect("valid"),
            1,
            repoint_plant::presets::case_study(),
            &cfg,
        )
        .expect("twin")
    }

    /// Health names a lossy bearer over the recent window and forgets an outage
    /// once it is that far behind; and it tells a switch clock ahead from
    /// telemetry stamped behind (a late backlog reads so too).
    #[test]
    fn health_names_recent_losses_and_clock_offsets() {
        let mut t = twin();
        let now = feed(&mut t, 0, 60, 20, 0);
        let (status, causes) = health_of(&t.status(), now);
        let lossy: Vec<&String> = causes.iter().filter(|c| c.contains("samples missing")).collect();
        assert_eq!(lossy.len(), 1, "{causes:?}");
        assert!(
            lossy[0].starts_with("bearer 2: ") && lossy[0].ends_with("in the last 60 s"),
            "{causes:?}"
        );
        assert_eq!(status, HealthStatus::Degraded, "{causes:?}");
        // An hour's outage, then 11 minutes clean: forgotten, though counted.
        let now = feed(&mut t, 3660, 660, 0, 0);
        let s = t.status();
        let (_, causes) = health_of(&s, now);
        assert!(!causes.iter().any(|c| c.contains("missing")), "{causes:?}");
        assert!(s.bearers[1].quality.missing > 300_000, "{:?}", s.bearers[1].quality);
        // Stamped 30 s behind the service's clock, then a clock 30 s ahead.
        let now = feed(&mut t, 4320, 20, 0, 30);
        let (_, causes) = health_of(&t.status(), now);
        assert!(
            causes
                .iter()
                .any(|c| c.starts_with("telemetry stamped 30 s behind the service's clock")),
            "{causes:?}"
        );
        let now = feed(&mut t, 4340, 20, 0, -30);
        let (_, causes) = health_of(&t.status(), now);
        assert!(
            causes.iter().any(|c| c == "switch clock 30 s ahead of the service's"),
            "{causes:?}"
        );
        assert!(!causes.iter().any(|c| c.contains("behind")), "{causes:?}");
    }

    /// A switch gone silent mid-throw: its health says so, and that where it
    /// stands is not known (its position is the last seen).
    #[test]
    fn silence_mid_throw_is_named() {
        let mut t = twin();
        feed(&mut t, 0, 20, 0, 0);
        let t0_s = 20.0;
        let now = feed_moving(&mut t, 20, 1, 0, 0, |s| {
            let into_s = (s.t_ns - T0) as f64 * 1e-9 - t0_s;
            (s.terminal_voltage_v, s.current_a, s.motor_speed_rad_s) = (60.0, 5.0, 80.0);
            s.cam_angle_rad = (1.6 * into_s) as f32;
            s.drive_status = repoint_api::DriveStatus::Running;
        });
        let status = t.status();
        assert!(status.in_throw, "a throw under way");
        let (_, causes) = health_of(&status, now + 30 * S);
        assert!(
            causes
                .iter()
                .any(|c| c.starts_with("no telemetry for 30 s, since a throw was under way")),
            "{causes:?}"
        );
        let (_, causes) = health_of(&status, now + 5 * S);
        assert!(!causes.iter().any(|c| c.contains("no telemetry")), "{causes:?}");
    }
}
