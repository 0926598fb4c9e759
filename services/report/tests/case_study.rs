//! The case study writes every file, and its report carries the model's numbers.

use repoint_plant::presets;
use repoint_report::CaseStudy;

#[test]
fn case_study_writes_plots_csv_and_report() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cs = CaseStudy::run(&presets::case_study()).expect("runs");
    let files = cs.write(dir.path()).expect("writes");
    for name in [
        "fig5_loads_offset.png",
        "fig6_torque_offset.png",
        "fig7_loads_y.png",
        "fig8_torque_y.png",
        "throw_one_of_three.png",
        "throw_all_three.png",
        "fig5_fig6_offset_one_of_three.csv",
        "throw_one_of_three.csv",
        "REPORT.md",
    ] {
        let path = dir.path().join(name);
        assert!(files.contains(&path), "{name} not reported as written");
        let bytes = std::fs::read(&path).expect("exists");
        assert!(bytes.len() > 500, "{name} is too small");
        if name.ends_with(".png") {
            assert_eq!(&bytes[1..4], b"PNG", "{name} is not a PNG");
        }
    }
    // The report's headline number is the profile's peak, not a constant.
    let peak = cs.offset_one.bearers[0].peaks.max_cam_torque_nm;
    let report = std::fs::read_to_string(dir.path().join("REPORT.md")).expect("report");
    assert!(
        report.contains(&format!("**{peak:.0} N·m**")),
        "peak {peak:.0} missing from report"
    );
    // The CSV has one row per angle (181) per working bearer (1), plus a header.
    let csv = std::fs::read_to_string(dir.path().join("fig5_fig6_offset_one_of_three.csv")).expect("csv");
    assert_eq!(csv.lines().count(), 182);
    // The Y layout's loads explained, with the model's own numbers.
    let (offset, y) = (&cs.offset_one.bearers[0].peaks, &cs.y_one.bearers[0].peaks);
    assert!(
        report.contains(&format!(
            "peak |P_h| {:.0} N against {:.0} N",
            y.max_abs_p_h_n, offset.max_abs_p_h_n
        )),
        "the Y layout's lateral loads missing"
    );
    assert!(y.max_abs_p_h_n < 0.6 * offset.max_abs_p_h_n, "|P_h| does not halve");
    // The failed bearers' floors: the locked rail would sag below them on the
    // working hopper alone, they take some of its load, and the rail leaves
    // them early in the stroke and comes back late.
    let f = &cs.floors;
    assert_eq!(f.sag_alone_m.len(), 2);
    assert!(f.sag_alone_m.iter().all(|&(_, sag)| sag > 0.0), "{:?}", f.sag_alone_m);
    assert!(f.p_v_n < f.p_v_alone_n, "{} vs {}", f.p_v_n, f.p_v_alone_n);
    assert!(0.0 < f.lift_off_rad && f.lift_off_rad < 0.5, "{}", f.lift_off_rad);
    assert!(
        2.6 < f.touch_down_rad && f.touch_down_rad < std::f64::consts::PI,
        "{}",
        f.touch_down_rad
    );
    assert!(report.contains("Near the ends the failed bearers' grooves hold the rail"));
    // The toe with bearers failed: every scenario has its row; the failed
    // bearers' grooves set the route in each, where on the paper's assumption
    // the toe would stand open without bearer 3.
    assert!(report.contains("The toe with bearers failed"));
    assert_eq!(cs.toe_gaps.len(), 7);
    let gap = |name: &str| cs.toe_gaps.iter().find(|(n, _)| n == name).expect(name).1;
    assert!(
        cs.toe_gaps.iter().all(|(_, (held, _))| *held < 1e-9),
        "{:?}",
        cs.toe_gaps
    );
    assert!(gap("all").1 < 1e-9 && gap("only bearer 3").1 < 1e-9);
    assert!(gap("without bearer 3").1 > repoint_plant::switch::TOE_GAP_TOLERANCE_M);
    assert!(
        report.contains("| without bearer 3 | 0.00 mm | yes | 4.75 mm |"),
        "{report}"
    );
    // The rail's inertia, tested: every throw time both ways, and at the paper's
    // 2 s the massless rail is close to the rail with its modes.
    assert!(report.contains("## The rail's inertia"), "no rail-inertia section");
    assert_eq!(cs.rail_inertia.len(), 6);
    // Every row's throw is one its drive held to its trajectory: a saturated
    // drive's throw would measure the drive, not the rail.
    for r in &cs.rail_inertia {
        for o in [&r.quasi_static, &r.dynamic] {
            assert!(
                matches!(
                    o,
                    repoint_report::rail_inertia::Outcome::Throw {
                        held_to_trajectory: true,
                        ..
                    }
                ),
                "{} s {}: {o:?}",
                r.throw_time_s,
                r.working
            );
        }
    }
    let slow = &cs.rail_inertia[0];
    assert_eq!(slow.throw_time_s, 2.0);
    match (&slow.quasi_static, &slow.dynamic) {
        (
            repoint_report::rail_inertia::Outcome::Throw {
                peak_cam_torque_nm: a, ..
            },
            repoint_report::rail_inertia::Outcome::Throw {
                peak_cam_torque_nm: b,
                ringing_m,
                ..
            },
        ) => {
            assert!((b / a - 1.0).abs() < 0.1, "{a} against {b}");
            assert!(ringing_m.0 > 0.0 || ringing_m.1 > 0.0, "the modes never rang");
        }
        other => panic!("the 2 s throw did not run both ways: {other:?}"),
    }
    if std::env::var_os("REPOINT_SHOW_REPORT").is_some() {
        println!("{report}");
    }
    // The throws locked, both ways.
    assert!(cs.throw_one.summary.duration_s.is_some() && cs.throw_back_one.summary.duration_s.is_some());
}
