//! The paper's case study (sec. III, Fig. 5-8 and the 2 s throw), reproduced.

use std::path::{Path, PathBuf};

use repoint_plant::quasi_static::{Direction, Profile, profile, stroke_angles};
use repoint_plant::{Layout, LockState, Switch, SwitchSim};

use crate::plot::{Panel, Series, write_png};
use crate::trace::Trace;
use crate::{ReportError, write_text};

/// What the paper reports (sec. III and IV).
pub mod paper {
    pub const PEAK_CAM_TORQUE_NM: f64 = 800.0;
    pub const MOTOR_TORQUE_NM: f64 = 16.0;
    pub const RATIO: f64 = 50.0;
    pub const Y_REDUCTION: f64 = 0.20;
    pub const THROW_TIME_S: f64 = 2.0;
}

/// Everything the case study computes.
pub struct CaseStudy {
    pub switch: Switch,
    /// The paper's worst case: only the 8 m bearer works.
    pub worst: usize,
    pub offset_one: Profile,
    pub y_one: Profile,
    pub offset_all: Profile,
    pub y_all: Profile,
    pub throw_one: Trace,
    pub throw_all: Trace,
    pub throw_back_one: Trace,
    /// (what was changed, peak cam torque one of three, first layout).
    pub sensitivity: Vec<(String, f64)>,
    /// The quasi-static rail against the rail with its modes.
    pub rail_inertia: Vec<crate::rail_inertia::Row>,
    /// The locked rail on the failed bearers' groove floors, one of three working.
    pub floors: Floors,
    /// Per failure scenario (`margins::scenarios`), how far the toe stands from
    /// its route locked reverse, m: held by every seated hopper, and by the
    /// working ones alone (the paper's assumption).
    pub toe_gaps: Vec<(String, (f64, f64))>,
}

/// The report's paragraph on where failed bearers leave the toe.
fn toe_markdown(gaps: &[(String, (f64, f64))]) -> String {
    let tol = repoint_plant::switch::TOE_GAP_TOLERANCE_M;
    let rows: Vec<String> = (gaps.iter())
        .map(|(name, (held, unheld))| {
            let set = |g: f64| if g <= tol { "yes" } else { "no" };
            format!(
                "| {name} | {:.2} mm | {} | {:.2} mm | {} |",
                held * 1e3,
                set(*held),
                unheld * 1e3,
                set(*unheld)
            )
        })
        .collect();
    let names = |f: &dyn Fn(&(f64, f64)) -> bool| -> String {
        let n: Vec<&str> = gaps.iter().filter(|(_, g)| f(g)).map(|(n, _)| n.as_str()).collect();
        if n.is_empty() { "none".into() } else { n.join(", ") }
    };
    let held_open = names(&|g| g.0 > tol);
    let unheld_open = names(&|g| g.1 > tol);
    format!(
        "8. **The toe with bearers failed.** The paper asks whether the remaining bearers \
can still throw; whether the toe then reaches its route is the other half. The working \
cams put the rail on its route at their bearers, and beyond the last hopper that holds \
it the unloaded rail runs straight. Locked, a failed bearer's hopper comes down into its \
groove where the load its floor carries (item 7) beats the rail's pull across all the way \
down its cam's path (a free cam takes no torque: only forces along the path count), \
and this model takes the groove to locate the rail there too (an assumption: the \
groove's shape is not given). Scenarios that leave the toe open: {held_open}. On \
the paper's assumption that a failed bearer holds nothing: {unheld_open}. Locked \
reverse, offset layout; the route counts as set within {:.1} mm (the UK obstruction \
test of detection, assumed):\n\n\
| Working | Toe from its route | Route set | Failed bearers holding nothing | Route set |\n\
|---|---|---|---|---|\n{}\n\n",
        tol * 1e3,
        rows.join("\n")
    )
}

/// What the failed bearers' groove floors do with one bearer of three working,
/// first layout (the paper holds the rail by the working hopper alone).
pub struct Floors {
    /// Per failed bearer: its position, m, and how far the locked rail would sag
    /// below its groove on the working hopper alone, m.
    pub sag_alone_m: Vec<(f64, f64)>,
    /// The working bearer's `P_v` locked normal: on the floors, and alone, N.
    pub p_v_n: f64,
    pub p_v_alone_n: f64,
    /// The cam angle at which the rail leaves the last floor (from normal) and
    /// touches the first (arriving reverse), rad.
    pub lift_off_rad: f64,
    pub touch_down_rad: f64,
}

impl Floors {
    /// The report's paragraph on them, with the peak's angle.
    fn markdown(&self, peak_at_rad: f64) -> String {
        if self.lift_off_rad.is_nan() {
            return "7. **The failed bearers' grooves.** The locked rail never comes down to \
them: the working hopper alone holds it above them, as in the paper.\n\n"
                .to_string();
        }
        let sag: Vec<String> = (self.sag_alone_m.iter())
            .filter(|(_, sag)| *sag > 0.0)
            .map(|(x, sag)| format!("{:.1} mm at {x} m", sag * 1e3))
            .collect();
        let between = (self.lift_off_rad..self.touch_down_rad).contains(&peak_at_rad);
        format!(
            "7. **Near the ends the failed bearers' grooves hold the rail.** Locked, with the \
working hopper alone holding it, the rail would sag {} below the failed bearers' \
grooves; their floors hold it there (the failed hoppers are clipped to the rail and \
cannot sink below their grooves), so locked normal the working bearer carries \
P_v = {:.0} N instead of {:.0} N. The rail leaves the floors at {:.1}° of cam travel \
and comes down on them again at {:.1}°; the peak, at {:.0}°, {}. The \
paper's figures hold the rail by the working hopper alone throughout.\n\n",
            sag.join(" and "),
            self.p_v_n,
            self.p_v_alone_n,
            self.lift_off_rad.to_degrees(),
            self.touch_down_rad.to_degrees(),
            peak_at_rad.to_degrees(),
            if between {
                "lies between, where the floors hold nothing"
            } else {
                "lies where a floor holds the rail"
            },
        )
    }

    fn of(switch: &Switch, worst: usize) -> Result<Self, ReportError> {
        let sup = switch.supports(&[worst])?;
        let alone = sup.vertical_support(0);
        let mut held = repoint_plant::rail::RailLoads::default();
        sup.loads_into(&alone, &[0.0], &[0.0], &mut held);
        let sag_alone_m = sup
            .groove_x_m
            .iter()
            .map(|&x| (x, -switch.rail.shape_at(&sup, &held, x).0))
            .collect();
        let on_floors = sup.loads(&[0.0], &[0.0]);
        // Whether a floor touches along the stroke, every 0.05° in one sweep (each
        // angle's floors settled from the last's); the first and last angle clear
        // of them, NaN where the rail never rests on one (the report says so).
        let mut state = repoint_plant::switch::LoadState::default();
        let touching: Vec<(f64, bool)> = (0..=3600)
            .map(|k| {
                let deg = f64::from(k) * 0.05;
                switch.load_state_into(&sup, &[deg.to_radians()], &mut state);
                (deg, state.vertical.engaged != 0)
            })
            .collect();
        let clear = |(deg, on): &(f64, bool)| (!on).then_some(*deg);
        let ends_touch = touching.first().is_some_and(|t| t.1) || touching.last().is_some_and(|t| t.1);
        let (lift_off, touch_down) = match ends_touch {
            true => (
                touching.iter().find_map(clear).unwrap_or(f64::NAN),
                touching.iter().rev().find_map(clear).unwrap_or(f64::NAN),
            ),
            false => (f64::NAN, f64::NAN),
        };
        Ok(Self {
            sag_alone_m,
            p_v_n: on_floors.vertical_n[0],
            p_v_alone_n: held.vertical_n[0],
            lift_off_rad: lift_off.to_radians(),
            touch_down_rad: touch_down.to_radians(),
        })
    }
}

pub(crate) const DT_S: f64 = 1e-3;

/// A change to a switch definition, for the sensitivity table.
type Edit = fn(&mut repoint_plant::SwitchParams);

fn with_layout(switch: &Switch, layout: Layout) -> Result<Switch, ReportError> {
    let mut p = switch.params.clone();
    p.layout = layout;
    Ok(Switch::new(p)?)
}

impl CaseStudy {
    /// Run the case study on `switch` (normally the `case-study-mainline` preset).
    pub fn run(switch: &Switch) -> Result<Self, ReportError> {
        let angles = stroke_angles(181);
        let dir = Direction::NormalToReverse;
        let all = switch.all_bearers();
        // The bearer furthest from the anchor is the paper's "actuator bearer" at 8 m.
        let worst = (0..switch.bearers.len())
            .max_by(|&a, &b| switch.bearers[a].position_m.total_cmp(&switch.bearers[b].position_m))
            .unwrap_or(0);
        let y = with_layout(switch, Layout::Y)?;
        let offset = with_layout(switch, Layout::Offset)?;
        let mut one = SwitchSim::new(offset.clone(), &[worst], DT_S)?;
        let timeout_s = one.throw_timeout_s();
        let throw_one = Trace::record(&mut one, LockState::Reverse, timeout_s).checked()?;
        let throw_back_one = Trace::record(&mut one, LockState::Normal, timeout_s).checked()?;
        let mut three = SwitchSim::new(offset.clone(), &all, DT_S)?;
        let throw_all = Trace::record(&mut three, LockState::Reverse, timeout_s).checked()?;

        let mut sensitivity = Vec::new();
        let variants: [(&str, Edit); 5] = [
            ("as shipped", |_| {}),
            ("hopper mass 150 kg (from 60)", |p| {
                p.actuator.cam.hopper_mass_kg = 150.0
            }),
            ("fixings 100 kg per bearer (from 30)", |p| {
                p.rail.fixing_mass_per_bearer_kg = 100.0
            }),
            ("one rail instead of the pair", |p| p.rail.rails = 1),
            ("a beam twice as stiff and twice as heavy (4 rails lumped)", |p| {
                p.rail.rails = 4
            }),
        ];
        for (label, edit) in variants {
            let mut p = offset.params.clone();
            edit(&mut p);
            let sw = Switch::new(p)?;
            let prof = profile(&sw, &[worst], &angles, dir)?;
            sensitivity.push((label.to_string(), prof.bearers[0].peaks.max_cam_torque_nm));
        }
        Ok(Self {
            offset_one: profile(&offset, &[worst], &angles, dir)?,
            y_one: profile(&y, &[worst], &angles, dir)?,
            offset_all: profile(&offset, &all, &angles, dir)?,
            y_all: profile(&y, &all, &angles, dir)?,
            throw_one,
            throw_all,
            throw_back_one,
            sensitivity,
            rail_inertia: crate::rail_inertia::compare(
                &offset,
                &[("one of three", vec![worst]), ("all three", all.clone())],
            )?,
            floors: Floors::of(&offset, worst)?,
            toe_gaps: (repoint_plant::margins::scenarios(offset.bearers.len()).into_iter())
                .map(|sc| {
                    let working: Vec<usize> = sc.working.iter().map(|b| b - 1).collect();
                    Ok((sc.name, offset.locked_toe_gaps_m(&working, LockState::Reverse)?))
                })
                .collect::<Result<_, ReportError>>()?,
            worst,
            switch: offset,
        })
    }

    /// Write plots, CSV and `REPORT.md` into `dir`; returns the files written.
    pub fn write(&self, dir: &Path) -> Result<Vec<PathBuf>, ReportError> {
        std::fs::create_dir_all(dir).map_err(|source| ReportError::Io {
            path: dir.display().to_string(),
            source,
        })?;
        let mut files = Vec::new();
        let mut put = |name: &str, text: &str| -> Result<(), ReportError> {
            let path = dir.join(name);
            write_text(&path, text)?;
            files.push(path);
            Ok(())
        };
        put("fig5_fig6_offset_one_of_three.csv", &self.offset_one.to_csv())?;
        put("fig7_fig8_y_one_of_three.csv", &self.y_one.to_csv())?;
        put("offset_all_three.csv", &self.offset_all.to_csv())?;
        put("y_all_three.csv", &self.y_all.to_csv())?;
        put("throw_one_of_three.csv", &self.throw_one.to_csv())?;
        put("throw_all_three.csv", &self.throw_all.to_csv())?;
        put("REPORT.md", &self.report())?;
        let pngs: [(&str, Vec<Panel<'_>>); 6] = [
            (
                "fig5_loads_offset.png",
                vec![loads_panel(
                    "Fig. 5 equivalent: bearer loads, first layout, one of three working",
                    &self.offset_one,
                )],
            ),
            (
                "fig6_torque_offset.png",
                vec![torque_panel(
                    "Fig. 6 equivalent: cam torque, first layout, one of three working",
                    &self.offset_one,
                )],
            ),
            (
                "fig7_loads_y.png",
                vec![loads_panel(
                    "Fig. 7 equivalent: bearer loads, Y layout, one of three working",
                    &self.y_one,
                )],
            ),
            (
                "fig8_torque_y.png",
                vec![torque_panel(
                    "Fig. 8 equivalent: cam torque, Y layout, one of three working",
                    &self.y_one,
                )],
            ),
            (
                "throw_one_of_three.png",
                throw_panels("2 s throw, one of three working", &self.throw_one),
            ),
            (
                "throw_all_three.png",
                throw_panels("2 s throw, all three working", &self.throw_all),
            ),
        ];
        for (name, panels) in pngs {
            let path = dir.join(name);
            write_png(&path, &panels)?;
            files.push(path);
        }
        Ok(files)
    }

    /// The comparison with the paper, as Markdown.
    pub fn report(&self) -> String {
        let one = &self.offset_one.bearers[0];
        let y = &self.y_one.bearers[0];
        let peak = one.peaks.max_cam_torque_nm;
        let y_peak = y.peaks.max_cam_torque_nm;
        let gh = &self.switch.bearers[self.worst].gearhead;
        let eta = gh.efficiency;
        let n = gh.ratio;
        let sign_change = first_sign_change(&self.offset_one.cam_angle_rad, &one.cam_torque_nm);
        let y_sign_change = first_sign_change(&self.y_one.cam_angle_rad, &y.cam_torque_nm);
        let w = self.worst;
        let t1 = &self.throw_one.summary;
        let tb = &self.throw_back_one.summary;
        let t3 = &self.throw_all.summary;
        let dur = |s: &repoint_plant::ThrowSummary| s.duration_s.map_or("did not lock".into(), |t| format!("{t:.2} s"));
        let vmax = |t: &Trace| t.peak(|s| s.voltage_v.abs()).into_iter().fold(0.0, f64::max);
        let sw = &self.switch;
        let pos = sw.bearers[w].position_m;
        let r_c = sw.bearers[w].cam.cam_radius_m;
        let (p_v, p_h) = (one.peaks.max_p_v_n, one.peaks.max_abs_p_h_n);
        let (y_p_v, y_p_h) = (y.peaks.max_p_v_n, y.peaks.max_abs_p_h_n);
        let kv = 3.0 * sw.rail.vertical.ei_n_m2 / pos.powi(3);
        let kh = 3.0 * sw.rail.lateral.ei_n_m2 / pos.powi(3);
        let all_peaks: Vec<String> = self
            .offset_all
            .bearers
            .iter()
            .map(|b| {
                format!(
                    "bearer {} ({} m): {:.0} N·m",
                    b.bearer, b.position_m, b.peaks.max_cam_torque_nm
                )
            })
            .collect();
        let sens: Vec<String> = self
            .sensitivity
            .iter()
            .map(|(l, t)| format!("| {l} | {t:.0} N·m | {:+.0}% |", 100.0 * (t / peak - 1.0)))
            .collect();
        let mut s = String::new();
        s.push_str(&format!(
            "# Case study: the paper's mainline switch, reproduced\n\n\
Generated by `repoint case-study` from the `{}` preset (every parameter and its \
source is in `services/plant/presets/case-study-mainline.toml`). Quasi-static \
curves use 181 cam angles; throws use the dynamic model at a {:.0} ms step.\n\n\
## Paper against model\n\n\
| Quantity | Paper (sec. III-IV) | This model |\n|---|---|---|\n\
| Peak cam torque, one of three working (bearer at {pos} m), first layout | about {:.0} N·m | **{peak:.0} N·m** at {:.0}° of cam travel |\n\
| Motor torque for it at {n:.0}:1 | about {:.0} N·m (= 800/50, no gear loss) | {:.1} N·m lossless, **{:.1} N·m** with η = {eta} |\n\
| Y layout against first, peak cam torque | about {:.0}% smaller | **{:.0}% smaller** ({y_peak:.0} N·m) |\n\
| Cam torque changes sign in the second half (rails drive the cam) | yes | **yes**, at {:.0}° (first), {:.0}° (Y) |\n\
| Throw time | about {:.0} s, like UK point machines | target {:.1} s; locked after **{}** (normal to reverse), {} (back) |\n\
| Runs from a UK signalling supply | yes | peak terminal voltage {:.0} V of {:.0} V, peak current {:.1} A, {:.0} J per throw |\n\n\
All three bearers working (not in the paper): {}. Throw locked after {}, {:.0} J.\n\n",
            sw.params.name,
            DT_S * 1e3,
            paper::PEAK_CAM_TORQUE_NM,
            one.peaks.max_cam_torque_at_rad.to_degrees(),
            paper::MOTOR_TORQUE_NM,
            peak / n,
            peak / (n * eta),
            paper::Y_REDUCTION * 100.0,
            100.0 * (1.0 - y_peak / peak),
            sign_change.map_or(f64::NAN, f64::to_degrees),
            y_sign_change.map_or(f64::NAN, f64::to_degrees),
            paper::THROW_TIME_S,
            sw.params.control.throw_time_s,
            dur(t1),
            dur(tb),
            vmax(&self.throw_one),
            sw.params.drive.supply_voltage_v,
            t1.peak_current_a[w],
            t1.electrical_energy_j,
            all_peaks.join("; "),
            dur(t3),
            t3.electrical_energy_j,
        ));
        s.push_str(&format!(
            "{}## Where the model and the paper differ, and why\n\n\
1. **Peak cam torque is {:.0}% {} the paper's.** The paper does not give hopper \
mass, fixing weights, how the rail pair was lumped, or the bearer positions; this \
model's values are assumptions (stated in the preset). Its loads can be checked by \
hand: the working bearer at {pos} m sees a vertical rail stiffness 3EI/L³ = {:.0} N/m \
(two 60E1 rails, I = 3038.3 cm⁴ each), so lifting the hopper r_c = {:.0} mm costs \
{:.0} N on top of the rail weight it carries (3qL/8 plus fixings), peak P_v = {p_v:.0} N; \
laterally 3EI/L³ = {:.0} N/m (I = 512.3 cm⁴) over a 2 r_c throw, peak |P_h| = {p_h:.0} N. \
What moves the peak, one bearer of three, first layout:\n\n\
| Change | Peak cam torque | vs shipped |\n|---|---|---|\n{}\n\n\
   Reaching 800 N·m needs loads about {:.1} times these: heavier hoppers and fixings, \
a stiffer lumped beam (e.g. more of the switch structure moving with the rails), or \
a shorter movable length. The paper's own figure cannot be recomputed without its inputs.\n\n\
2. **Motor torque.** The paper's 16 N·m is 800/50: no gear loss. With a planetary \
efficiency of {eta} the motor must give 1/η more when it drives the load, and the rails \
back-drive it (η less) in the second half.\n\n\
3. **The Y layout saves {:.0}%, not about 20%.** In Y the rail's unstressed line is \
midway, so the lateral load helps the cam over the first half (as the paper says). \
How much that saves depends on the lateral term's share of the torque. Here the \
lateral second moment is a sixth of the vertical one, so the lateral load is small \
beside the vertical (peak |P_h| {p_h:.0} N against P_v {p_v:.0} N). The paper's 20% \
implies a relatively larger lateral load, e.g. a larger throw or a stiffer lateral \
section than assumed here. The paper also says the Y layout's *loads* are about 20% \
smaller. In this model they are not, uniformly: the vertical load does not depend on \
where the unstressed line is (peak P_v {y_p_v:.0} N in Y against {p_v:.0} N), while the \
lateral load halves (peak |P_h| {y_p_h:.0} N against {p_h:.0} N), because the rail is bent \
at most half the throw either way instead of the whole throw one way. So the bearer's \
lateral load is {:.0}% smaller, the vertical one the same, and the torque falls by the \
lateral term's share only.\n\n\
4. **Sign change.** Agrees: past about 90° the vertical load pushes the hopper down \
its path and the cam is driven (regenerating through the drive).\n\n\
5. **Throw time.** The controller follows a {:.1} s minimum-jerk trajectory; the \
switch counts as locked when every working cam is within {:.1}° of its end, which \
happens before the trajectory ends. The paper's ~2 s is a design assumption, not a \
simulated result, so this agrees by construction; what the model adds is that the \
drive (current limit {:.0} A, {:.0} V) can follow it with one bearer of three.\n\n\
6. **Dynamics the paper's figures do not show.** Backlash is taken up at low torque \
before the load is lifted; the impact when the load reverses (second half) is visible \
in the throw plots as a short current and torque transient.\n\n\
{}## Files\n\n\
- `fig5_loads_offset.png`, `fig6_torque_offset.png`, `fig7_loads_y.png`, `fig8_torque_y.png`: \
the paper's Fig. 5-8 (one of three working); data in `fig5_fig6_offset_one_of_three.csv`, \
`fig7_fig8_y_one_of_three.csv`; all three working in `offset_all_three.csv`, `y_all_three.csv`.\n\
- `throw_one_of_three.png`, `throw_all_three.png` (+ `.csv`): motor current, speed, cam \
angle and cam torque over a simulated throw.\n",
            crate::rail_inertia::markdown(&self.rail_inertia),
            100.0 * (peak / paper::PEAK_CAM_TORQUE_NM - 1.0).abs(),
            if peak < paper::PEAK_CAM_TORQUE_NM {
                "below"
            } else {
                "above"
            },
            kv,
            r_c * 1e3,
            kv * r_c,
            kh,
            sens.join("\n"),
            paper::PEAK_CAM_TORQUE_NM / peak,
            100.0 * (1.0 - y_peak / peak),
            100.0 * (1.0 - y_p_h / p_h),
            sw.params.control.throw_time_s,
            sw.bearers[w].cam.lock_tolerance_rad.to_degrees(),
            sw.params.drive.current_limit_a,
            sw.params.drive.supply_voltage_v,
            self.floors.markdown(one.peaks.max_cam_torque_at_rad) + &toe_markdown(&self.toe_gaps),
        ));
        s
    }
}

fn first_sign_change(angles: &[f64], torque: &[f64]) -> Option<f64> {
    torque
        .windows(2)
        .position(|w| w[0] > 0.0 && w[1] <= 0.0)
        .map(|k| angles[k + 1])
}

fn loads_panel<'a>(title: &'a str, p: &Profile) -> Panel<'a> {
    let b = &p.bearers[0];
    let deg: Vec<f64> = p.cam_angle_rad.iter().map(|a| a.to_degrees()).collect();
    let r_c = b.cam_radius_m;
    let pts = |v: &[f64]| deg.iter().copied().zip(v.iter().map(|x| x / 1e3)).collect();
    let tangential: Vec<f64> = b.cam_torque_nm.iter().map(|t| t / r_c).collect();
    Panel {
        fills: vec![],
        title,
        x_label: "cam angle (deg)",
        y_label: "load (kN)",
        series: vec![
            Series {
                name: "vertical P_v",
                points: pts(&b.p_v_n),
            },
            Series {
                name: "horizontal P_h",
                points: pts(&b.p_h_n),
            },
            Series {
                name: "resultant along travel (T/r_c)",
                points: pts(&tangential),
            },
        ],
    }
}

fn torque_panel<'a>(title: &'a str, p: &Profile) -> Panel<'a> {
    let b = &p.bearers[0];
    let deg: Vec<f64> = p.cam_angle_rad.iter().map(|a| a.to_degrees()).collect();
    Panel {
        fills: vec![],
        title,
        x_label: "cam angle (deg)",
        y_label: "torque (N·m)",
        series: vec![
            Series {
                name: "cam torque",
                points: deg.iter().copied().zip(b.cam_torque_nm.iter().copied()).collect(),
            },
            Series {
                name: "motor torque x 10",
                points: deg
                    .iter()
                    .copied()
                    .zip(b.motor_torque_nm.iter().map(|t| 10.0 * t))
                    .collect(),
            },
        ],
    }
}

fn throw_panels<'a>(title: &'a str, t: &Trace) -> Vec<Panel<'a>> {
    let series = |f: &dyn Fn(&crate::trace::Sample) -> f64| -> Vec<Series<'a>> {
        (0..t.bearers.len())
            .map(|j| Series {
                name: ["bearer 1", "bearer 2", "bearer 3", "bearer 4", "bearer 5", "bearer 6"][t.bearers[j].min(6) - 1],
                points: t.samples.iter().map(|row| (row[j].time_s, f(&row[j]))).collect(),
            })
            .collect()
    };
    vec![
        Panel {
            fills: vec![],
            title,
            x_label: "time (s)",
            y_label: "motor current (A)",
            series: series(&|s| s.current_a),
        },
        Panel {
            fills: vec![],
            title: "motor speed",
            x_label: "time (s)",
            y_label: "rad/s",
            series: series(&|s| s.motor_speed_rad_s),
        },
        Panel {
            fills: vec![],
            title: "cam angle",
            x_label: "time (s)",
            y_label: "deg",
            series: series(&|s| s.cam_angle_rad.to_degrees()),
        },
        Panel {
            fills: vec![],
            title: "cam torque",
            x_label: "time (s)",
            y_label: "N·m",
            series: series(&|s| s.cam_torque_nm),
        },
    ]
}
