//! The viewer's layout, sent with every recording and stream so a maintainer sees
//! a designed view rather than the viewer's guess (and never a layout left over
//! from an older recording: each blueprint is made active).
//!
//! ```text
//! tabs: Fleet | site-1/sw-001 | site-1/sw-002 | ...
//!   Fleet:   3D of every switch side by side (coloured by health) | lowest N-1 margin per switch | every switch's log
//!   switch:  3D of its rails and hoppers, margins and toe gaps per scenario, its log | a tab per bearer:
//!            current, motor speed, cam angle, cam torque, temperatures (measured against model),
//!            friction, winding resistance, rail load (estimate with ±1 σ)
//! ```
//!
//! The SDK's own builder cannot set a 3D view's camera, so views and containers
//! are logged here as the blueprint archetypes they are; ids are derived from
//! names, so a blueprint sent again (a switch added) keeps the same views.

use re_sdk::RecordingStream;
use re_sdk::blueprint::components::{
    ActiveTab, AutoLayout, AutoViews, ColumnShare, ContainerKind, Corner2D, Eye3DKind, IncludedContent,
    QueryExpression, RootContainer, RowShare, ViewClass,
};
use re_sdk::blueprint::components::{PanelState, TimelineName};
use re_sdk::external::re_log_types::BlueprintActivationCommand;
use re_sdk_types::blueprint::archetypes::{
    ContainerBlueprint, EyeControls3D, PanelBlueprint, PlotLegend, TimeAxis, TimePanelBlueprint, ViewBlueprint,
    ViewContents, ViewportBlueprint,
};
use re_sdk_types::components::{Name, Position3D, Vector3D};
use re_sdk_types::datatypes::{TimeInt, TimeRange, TimeRangeBoundary};

use crate::ViewError;

/// A switch as the layout needs it.
#[derive(Debug, Clone, PartialEq)]
pub struct SwitchLayout {
    pub site: String,
    pub switch: String,
    pub bearers: Vec<u8>,
    /// Where its bearers sit from the heel, m (the camera looks at them).
    pub bearer_span_m: (f64, f64),
    pub gauge_m: f64,
    /// Displacements drawn this many times their size.
    pub exaggeration: f64,
}

impl SwitchLayout {
    pub fn root(&self) -> String {
        format!("{}/{}", self.site, self.switch)
    }
}

/// How much telemetry a live series shows: the last 30 s (a few throws).
const LIVE_WINDOW_NS: i64 = 30_000_000_000;

/// A node of the layout.
enum Node {
    Container {
        name: String,
        kind: ContainerKind,
        children: Vec<Node>,
        shares: Vec<f32>,
        /// The tab shown first (tabs only).
        active: usize,
    },
    View {
        name: String,
        class: &'static str,
        origin: String,
        contents: Vec<String>,
        property: Property,
    },
}

enum Property {
    None,
    /// A time series showing the last `LIVE_WINDOW_NS` before the cursor.
    LiveWindow,
    /// A 3D camera at `eye` looking at `target`, z up.
    Eye {
        eye: [f32; 3],
        target: [f32; 3],
    },
}

fn container(name: &str, kind: ContainerKind, children: Vec<Node>, shares: &[f32]) -> Node {
    debug_assert!(
        shares.is_empty() || shares.len() == children.len(),
        "{name}: a share per child"
    );
    Node::Container {
        name: name.to_string(),
        kind,
        children,
        shares: shares.to_vec(),
        active: 0,
    }
}

fn view(name: String, class: &'static str, origin: &str, contents: &[&str], property: Property) -> Node {
    Node::View {
        name,
        class,
        origin: origin.to_string(),
        contents: contents.iter().map(|s| s.to_string()).collect(),
        property,
    }
}

fn series(name: String, contents: &[&str], property: Property) -> Node {
    view(name, "TimeSeries", "/", contents, property)
}

/// The whole layout for `switches` (tabs in name order), with `focus` (a
/// `site/switch`, or `site/switch/bearer`) the tab shown first if it is one of them.
fn layout(switches: &[SwitchLayout], focus: Option<&str>) -> Node {
    let mut sorted: Vec<&SwitchLayout> = switches.iter().collect();
    sorted.sort_by(|a, b| (&a.site, &a.switch).cmp(&(&b.site, &b.switch)));
    // Query expressions take `/**` only at the end: each switch is named.
    let each = |leaf: &str| -> Vec<String> { switches.iter().map(|s| format!("/{}/{leaf}", s.root())).collect() };
    let (margins, logs) = (each("n_minus_1_margin_nm"), each("log"));
    let fleet = container(
        "Fleet",
        ContainerKind::Horizontal,
        vec![
            view(
                "Fleet: every switch, coloured by health (green ok, amber degraded, red fault, grey idle)".into(),
                "3D",
                "/",
                &["/**"],
                fleet_eye(switches),
            ),
            container(
                "Fleet margins and log",
                ContainerKind::Vertical,
                vec![
                    series(
                        "Fleet: lowest torque margin with one bearer failed (N-1), per switch, N·m".into(),
                        &margins.iter().map(String::as_str).collect::<Vec<_>>(),
                        Property::None,
                    ),
                    view(
                        "Fleet: log of every switch".into(),
                        "TextLog",
                        "/",
                        &logs.iter().map(String::as_str).collect::<Vec<_>>(),
                        Property::None,
                    ),
                ],
                &[1.0, 1.0],
            ),
        ],
        &[1.4, 1.0],
    );
    let mut tabs = vec![fleet];
    tabs.extend(sorted.iter().map(|s| switch_layout(s, focus)));
    // `site/switch`, or `site/switch/bearer` to open that bearer's tab too.
    let switch_of = |f: &str| f.splitn(3, '/').take(2).collect::<Vec<_>>().join("/");
    let active = sorted
        .iter()
        .position(|s| focus.map(switch_of).as_deref() == Some(s.root().as_str()))
        .map_or(0, |i| i + 1);
    container("repoint-twin", ContainerKind::Tabs, tabs, &[]).with_active(active)
}

impl Node {
    /// A tabs container showing its `i`th child first.
    fn with_active(mut self, i: usize) -> Self {
        if let Node::Container { active, .. } = &mut self {
            *active = i;
        }
        self
    }
}

/// The fleet from above its heel end, looking along the switches laid side by
/// side (`FLEET_SPACING_M` apart across the track, in the order first heard).
fn fleet_eye(switches: &[SwitchLayout]) -> Property {
    let width = (switches.len().max(1) as f32 - 1.0) * crate::FLEET_SPACING_M;
    let length = switches.iter().map(|s| s.bearer_span_m.1).fold(10.0, f64::max) as f32;
    let reach = width.max(length);
    Property::Eye {
        eye: [-0.4 * reach, width / 2.0 - 0.9 * reach, 0.6 * reach],
        target: [length / 2.0, width / 2.0, 0.0],
    }
}

fn switch_layout(s: &SwitchLayout, focus: Option<&str>) -> Node {
    let root = s.root();
    let name = &s.switch;
    let (first, last) = s.bearer_span_m;
    let mid = ((first + last) / 2.0) as f32;
    let span = ((last - first).max(2.0) + 4.0) as f32;
    // From above and beside the bearers, looking down across the track: the
    // rails' lateral bend and the hoppers' lift both show.
    let eye = Property::Eye {
        eye: [mid - 0.25 * span, -(s.gauge_m as f32) - 0.6 * span, 0.45 * span],
        target: [mid, 0.0, -0.1],
    };
    let overview = container(
        &format!("{root}: scene"),
        ContainerKind::Vertical,
        vec![
            view(
                format!("{root}: rails and hoppers, displacements ×{:.0}", s.exaggeration),
                "3D",
                &root,
                &["$origin/scene/**"],
                eye,
            ),
            series(
                format!("{root}: minimum torque margin per failure scenario, N·m"),
                &[&format!("/{root}/margin_nm")],
                Property::None,
            ),
            series(
                format!("{root}: rail toe's gap to its route when locked, per failure scenario, mm"),
                &[&format!("/{root}/toe_gap_mm")],
                Property::None,
            ),
            view(
                format!("{root}: log"),
                "TextLog",
                &root,
                &["$origin/log"],
                Property::None,
            ),
        ],
        &[2.2, 1.0, 0.8, 0.8],
    );
    let shown = focus
        .and_then(|f| f.strip_prefix(&format!("{root}/")))
        .and_then(|b| b.parse::<u8>().ok())
        .and_then(|b| s.bearers.iter().position(|&x| x == b))
        .unwrap_or(0);
    let bearers = container(
        &format!("{root}: bearers"),
        ContainerKind::Tabs,
        s.bearers.iter().map(|&b| bearer_layout(&root, name, b)).collect(),
        &[],
    )
    .with_active(shown);
    container(&root, ContainerKind::Horizontal, vec![overview, bearers], &[1.0, 1.3])
}

fn bearer_layout(root: &str, name: &str, b: u8) -> Node {
    let path = format!("/{root}/bearer/{b}");
    let one = |quantity: &str, title: &str, live: bool| {
        series(
            format!("{name} bearer {b}: {title}"),
            &[&format!("{path}/{quantity}")],
            if live { Property::LiveWindow } else { Property::None },
        )
    };
    container(
        &format!("{root} bearer {b}"),
        ContainerKind::Grid,
        vec![
            one("current_a", "current, A", true),
            one("motor_speed_rad_s", "motor speed, rad/s", true),
            one("cam_angle_rad", "cam angle, rad", true),
            one("cam_torque_nm", "cam torque, N·m", true),
            one("temperature_c", "temperatures, °C", false),
            one("estimate/friction", "friction / definition, ±1 σ", false),
            one("estimate/resistance", "winding resistance / definition, ±1 σ", false),
            one("estimate/rail_load", "rail load / model, ±1 σ", false),
        ],
        &[],
    )
}

/// A stable id for a node: from its kind and name.
fn id(kind: &str, name: &str) -> uuid::Uuid {
    // FNV-1a, 128 bit: deterministic across processes and releases.
    let mut h: u128 = 0x6c62272e07bb014262b821756295c58d;
    for b in kind.bytes().chain([0]).chain(name.bytes()) {
        h ^= u128::from(b);
        h = h.wrapping_mul(0x0000000001000000000000000000013B);
    }
    uuid::Uuid::from_u128(h)
}

fn path_of(node: &Node) -> String {
    match node {
        Node::Container { name, .. } => format!("container/{}", id("container", name)),
        Node::View { name, .. } => format!("view/{}", id("view", name)),
    }
}

fn log_node(bp: &RecordingStream, node: &Node) -> Result<(), ViewError> {
    match node {
        Node::Container {
            kind,
            children,
            shares,
            name,
            active,
        } => {
            for c in children {
                log_node(bp, c)?;
            }
            let mut arch = ContainerBlueprint::new(*kind)
                .with_display_name(Name(name.clone().into()))
                .with_contents(children.iter().map(|c| IncludedContent(path_of(c).into())));
            if !shares.is_empty() {
                arch = match kind {
                    ContainerKind::Vertical => arch.with_row_shares(shares.iter().map(|&s| RowShare(s.into()))),
                    _ => arch.with_col_shares(shares.iter().map(|&s| ColumnShare(s.into()))),
                };
            }
            if *kind == ContainerKind::Tabs
                && let Some(shown) = children.get(*active).or(children.first())
            {
                arch = arch.with_active_tab(ActiveTab(path_of(shown).as_str().into()));
            }
            bp.log(path_of(node), &arch).map_err(rerun_error)
        }
        Node::View {
            name,
            class,
            origin,
            contents,
            property,
        } => {
            let path = path_of(node);
            bp.log(
                format!("{path}/ViewContents"),
                &ViewContents::new(contents.iter().map(|q| QueryExpression(q.clone().into()))),
            )
            .map_err(rerun_error)?;
            bp.log(
                path.clone(),
                &ViewBlueprint::new(ViewClass((*class).into()))
                    .with_display_name(Name(name.clone().into()))
                    .with_space_origin(origin.as_str()),
            )
            .map_err(rerun_error)?;
            match property {
                Property::None => {}
                Property::LiveWindow => {
                    let range = TimeRange {
                        start: TimeRangeBoundary::CursorRelative(TimeInt(-LIVE_WINDOW_NS)),
                        end: TimeRangeBoundary::CursorRelative(TimeInt(0)),
                    };
                    bp.log(format!("{path}/TimeAxis"), &TimeAxis::new().with_view_range(range))
                        .map_err(rerun_error)?;
                }
                Property::Eye { eye, target } => {
                    bp.log(
                        format!("{path}/EyeControls3D"),
                        &EyeControls3D::new()
                            .with_kind(Eye3DKind::Orbital)
                            .with_position(Position3D::from(*eye))
                            .with_look_target(Position3D::from(*target))
                            .with_eye_up(Vector3D::from([0.0, 0.0, 1.0])),
                    )
                    .map_err(rerun_error)?;
                }
            }
            if *class == "TimeSeries" {
                bp.log(
                    format!("{path}/PlotLegend"),
                    &PlotLegend::new().with_corner(Corner2D::LeftTop),
                )
                .map_err(rerun_error)?;
            }
            Ok(())
        }
    }
}

/// The layout of `repoint curves`: per bearer a tab, in it each quantity
/// against cam angle (this throw, the reference and its band, the deviation,
/// a compared throw) and the throw against time, and the summary in words.
pub fn send_curves(rec: &RecordingStream, c: &repoint_twin_core::curves::ThrowCurves) -> Result<(), ViewError> {
    let t = &c.throw;
    let root = format!("{}/{}/throw/{}", t.site, t.switch, t.id.unwrap_or(0));
    let unit = |q: &str| match q.rsplit('_').next() {
        Some("a") => "A",
        Some("s") => "rad/s",
        Some("nm") => "N·m",
        Some("v") => "V",
        Some("rad") => "rad",
        Some("c") => "°C",
        _ => "",
    };
    let bearers = c
        .bearers
        .iter()
        .map(|b| {
            let path = format!("/{root}/bearer/{}", b.bearer);
            let mut views: Vec<Node> = b
                .by_cam_angle
                .iter()
                .map(|q| {
                    series(
                        format!(
                            "{} bearer {} {}: {}, {} against cam angle, degrees",
                            t.switch,
                            b.bearer,
                            root_tail(&root),
                            q.quantity,
                            unit(&q.quantity)
                        ),
                        &[&format!("{path}/by_cam_angle/{}/**", q.quantity)],
                        Property::None,
                    )
                })
                .collect();
            views.push(series(
                format!(
                    "{} bearer {} {}: against time since its start, s",
                    t.switch,
                    b.bearer,
                    root_tail(&root)
                ),
                &[&format!("{path}/by_time/**")],
                Property::None,
            ));
            container(&format!("{root} bearer {}", b.bearer), ContainerKind::Grid, views, &[])
        })
        .collect();
    let layout = container(
        &format!("{root}: curves"),
        ContainerKind::Horizontal,
        vec![
            container(&format!("{root}: bearers"), ContainerKind::Tabs, bearers, &[]),
            view(
                format!("{}/{} {}: summary", t.site, t.switch, root_tail(&root)),
                "TextDocument",
                "/",
                &[&format!("/{root}/summary")],
                Property::None,
            ),
        ],
        &[3.0, 1.0],
    );
    send_layout(rec, &layout)
}

/// `throw 12` from `site/switch/throw/12`.
fn root_tail(root: &str) -> String {
    root.rsplit('/')
        .next()
        .map_or_else(String::new, |id| format!("throw {id}"))
}

fn rerun_error(e: impl std::fmt::Display) -> ViewError {
    ViewError::Rerun(e.to_string())
}

/// Send the layout for `switches` on `rec` and make it the active one, showing
/// `focus` (a `site/switch`) first if given.
pub fn send(rec: &RecordingStream, switches: &[SwitchLayout], focus: Option<&str>) -> Result<(), ViewError> {
    let root = layout(switches, focus);
    send_layout(rec, &root)
}

/// Log `root` as the viewport of a new blueprint, panels folded, and make it active.
fn send_layout(rec: &RecordingStream, root: &Node) -> Result<(), ViewError> {
    let (bp, storage) = re_sdk::RecordingStreamBuilder::new(crate::APPLICATION_ID)
        .recording_id(re_sdk::external::re_log_types::RecordingId::random())
        .blueprint()
        .memory()
        .map_err(rerun_error)?;
    bp.set_time_sequence("blueprint", 0);
    log_node(&bp, root)?;
    // The data, not the viewer's own panels, gets the screen: the blueprint tree
    // and the selection panel start folded away (a click opens them).
    for panel in ["blueprint_panel", "selection_panel"] {
        bp.log(panel, &PanelBlueprint::new().with_state(PanelState::Collapsed))
            .map_err(rerun_error)?;
    }
    bp.log(
        "time_panel",
        &TimePanelBlueprint::new().with_timeline(TimelineName(crate::TIMELINE.into())),
    )
    .map_err(rerun_error)?;
    bp.log(
        "viewport",
        &ViewportBlueprint::new()
            .with_root_container(RootContainer(id("container", root_name(root)).into()))
            .with_auto_layout(AutoLayout(false.into()))
            .with_auto_views(AutoViews(false.into())),
    )
    .map_err(rerun_error)?;
    bp.flush_blocking().map_err(rerun_error)?;
    let msgs = storage.take();
    let Some(blueprint_id) = msgs.first().map(|m| m.store_id().clone()) else {
        return Err(ViewError::Rerun("the blueprint came out empty".into()));
    };
    rec.send_blueprint(
        msgs,
        BlueprintActivationCommand {
            blueprint_id,
            make_active: true,
            make_default: true,
        },
    );
    Ok(())
}

fn root_name(node: &Node) -> &str {
    match node {
        Node::Container { name, .. } | Node::View { name, .. } => name,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sw(name: &str) -> SwitchLayout {
        SwitchLayout {
            site: "site-1".into(),
            switch: name.into(),
            bearers: vec![1, 2, 3],
            bearer_span_m: (6.0, 14.0),
            gauge_m: 1.435,
            exaggeration: 3.0,
        }
    }

    fn names(node: &Node, out: &mut Vec<String>) {
        match node {
            Node::Container { children, .. } => children.iter().for_each(|c| names(c, out)),
            Node::View { name, .. } => out.push(name.clone()),
        }
    }

    #[test]
    fn every_view_says_its_switch_and_bearer_and_ids_are_unique() {
        let l = layout(&[sw("sw-002"), sw("sw-001")], None);
        let mut v = Vec::new();
        names(&l, &mut v);
        // Fleet: 3, per switch: 4 (scene, margins, toe gaps, log) + 8 per bearer.
        assert_eq!(v.len(), 3 + 2 * (4 + 8 * 3));
        assert!(v[3].starts_with("site-1/sw-001"), "tabs in name order: {}", v[3]);
        let unique: std::collections::HashSet<_> = v.iter().map(|n| id("view", n)).collect();
        assert_eq!(unique.len(), v.len(), "two views share an id");
        for n in v.iter().filter(|n| !n.starts_with("Fleet")) {
            assert!(n.contains("sw-00"), "`{n}` does not say its switch");
        }
        for n in v
            .iter()
            .filter(|n| !n.contains("log") && !n.contains("coloured") && !n.contains("rails"))
        {
            assert!(n.contains(", ") || n.contains('/'), "`{n}` has no unit or ratio");
        }
    }
}
