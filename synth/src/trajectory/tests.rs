use std::f64::consts::{PI, TAU};

use super::evaluation::EVAL_KNOT_SPACING_M;
use super::*;
use crate::error::SynthError;
use crate::pose::{Motion, RobotPose};

/// Poses every `dt_s` over the whole run, both ends included.
fn sample(traj: &Trajectory, dt_s: f64) -> Vec<(f64, RobotPose)> {
    let n = (traj.duration_s() / dt_s).ceil() as usize;
    (0..=n).map(|i| (i as f64 * dt_s).min(traj.duration_s())).map(|t| (t, traj.pose_at(t))).collect()
}

fn small_mapping() -> MappingSpec {
    MappingSpec { min_m: [1.0, -0.5], max_m: [1.3, -0.35], ..MappingSpec::default() }
}

#[test]
fn default_lane_spacing_is_about_18_mm() {
    let spacing = default_lane_spacing_m(PAPER_FOOTPRINT_ACROSS_M, PAPER_BORDER_ACROSS_M);
    assert!((spacing - 0.018).abs() < 0.0005, "{spacing}");
    assert!((PAPER_BORDER_ACROSS_M - 0.00373).abs() < 1e-5);
    assert_eq!(MappingSpec::default().lane_spacing_m, spacing);
    // Usable length along track over the frame advance at 60 Hz and 0.2 m/s.
    let frames = (PAPER_FOOTPRINT_ALONG_M - 2.0 * PAPER_BORDER_ALONG_M) / (0.2 / 60.0);
    assert!(frames >= 4.0, "{frames}");
}

#[test]
fn mapping_speed_is_cruise_on_straight_lanes() {
    let spec = MappingSpec::default();
    let traj = Trajectory::mapping(&spec, 3).unwrap();
    let mut on_lane = 0;
    for (t, pose) in sample(&traj, 0.01) {
        let speed = traj.speed_at(t);
        assert!(speed <= spec.speed_m_s * (1.0 + 1e-4), "t {t}: {speed}");
        if pose.x_m > spec.min_m[0] + 0.1 && pose.x_m < spec.max_m[0] - 0.1 {
            assert!((speed - spec.speed_m_s).abs() < 1e-4, "t {t}: speed {speed}");
            on_lane += 1;
        }
    }
    assert!(on_lane > 100_000, "{on_lane}");
    // Lanes of 2 m at 0.2 m/s plus slow turns.
    let lanes = spec.lane_ys_m().len() as f64;
    assert!(traj.duration_s() > lanes * 10.0 && traj.duration_s() < lanes * 14.0, "{}", traj.duration_s());
}

#[test]
fn mapping_lanes_cover_the_rectangle_with_the_spacing() {
    let spec = MappingSpec::default();
    let ys = spec.lane_ys_m();
    assert_eq!(ys[0], spec.min_m[1]);
    assert_eq!(*ys.last().unwrap(), spec.max_m[1]);
    let n = (ys.len() - 1) as f64;
    for pair in ys.windows(2) {
        let gap = pair[1] - pair[0];
        assert!(gap <= spec.lane_spacing_m * (1.0 + 1e-9), "{gap}");
        assert!(gap >= spec.lane_spacing_m * (n - 1.0) / n, "{gap}");
    }
    // The robot drives every lane, alternating direction, and stays on it.
    let traj = Trajectory::mapping(&spec, 5).unwrap();
    let mut visits = vec![0usize; ys.len()];
    for (t, pose) in sample(&traj, 0.02) {
        if (pose.x_m - 1.0).abs() > 0.9 {
            continue;
        }
        let k = ((pose.y_m - spec.min_m[1]) / spec.effective_lane_spacing_m()).round() as usize;
        assert!((pose.y_m - ys[k]).abs() < 0.001, "t {t}: y {} far from lane {k}", pose.y_m);
        let ([vx, _], _) = traj.velocity_at(t);
        assert_eq!(vx > 0.0, k.is_multiple_of(2), "lane {k} driven the wrong way");
        visits[k] += 1;
    }
    assert!(visits.iter().all(|&v| v > 100), "{visits:?}");
}

#[test]
fn mapping_stays_inside_the_rectangle_grown_by_the_turn() {
    let spec = small_mapping();
    let overshoot = spec.turn_overshoot_m();
    let radius = spec.effective_lane_spacing_m() / 2.0;
    assert!(overshoot > radius && overshoot < 1.25 * radius, "{overshoot} vs radius {radius}");
    let traj = Trajectory::mapping(&spec, 1).unwrap();
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for (_, p) in sample(&traj, 0.001) {
        lo = [lo[0].min(p.x_m), lo[1].min(p.y_m)];
        hi = [hi[0].max(p.x_m), hi[1].max(p.y_m)];
    }
    let tol = 1e-7;
    assert!(lo[0] >= spec.min_m[0] - overshoot - tol && hi[0] <= spec.max_m[0] + overshoot + tol);
    // The wobble fades out at the lane ends, so across the lanes it stays within ±1 mm.
    assert!(lo[1] >= spec.min_m[1] - 0.001 && hi[1] <= spec.max_m[1] + 0.001, "{lo:?} {hi:?}");
    // The turns do reach out that far.
    assert!(hi[0] > spec.max_m[0] + 0.95 * overshoot && lo[0] < spec.min_m[0] - 0.95 * overshoot);
    assert!((traj.bounds_m().1[1] - spec.max_m[1]).abs() < 0.001);
}

#[test]
fn mapping_is_continuous() {
    let spec = small_mapping();
    let traj = Trajectory::mapping(&spec, 9).unwrap();
    let dt = 0.001;
    let samples = sample(&traj, dt);
    let max_accel = spec.accel_m_s2.hypot(spec.max_lateral_accel_m_s2);
    for w in samples.windows(2) {
        let ((t0, a), (t1, b)) = (w[0], w[1]);
        let h = t1 - t0;
        if h <= 0.0 {
            continue;
        }
        let step = (b.x_m - a.x_m).hypot(b.y_m - a.y_m);
        assert!(step <= spec.speed_m_s * h * (1.0 + 1e-3) + 1e-9, "t {t0}: jump {step}");
        let turn = (b.yaw_rad - a.yaw_rad).abs();
        assert!(turn <= spec.max_yaw_rate_rad_s * h * 1.02 + 1e-9, "t {t0}: yaw jump {turn}");
        let (v0, w0) = traj.velocity_at(t0);
        let (v1, w1) = traj.velocity_at(t1);
        let dv = (v1[0] - v0[0]).hypot(v1[1] - v0[1]);
        assert!(dv <= max_accel * h * 1.1 + 1e-9, "t {t0}: velocity jump {dv}");
        assert!(w0.abs() <= spec.max_yaw_rate_rad_s * 1.02, "t {t0}: yaw rate {w0}");
        assert!((w1 - w0).abs() < 0.2, "t {t0}: yaw rate jump {}", w1 - w0);
        // Velocity is the derivative of position.
        let mid = 0.5 * (t0 + t1);
        let (vm, wm) = traj.velocity_at(mid);
        assert!(((b.x_m - a.x_m) / h - vm[0]).abs() < 1e-3, "t {t0}");
        assert!(((b.y_m - a.y_m) / h - vm[1]).abs() < 1e-3, "t {t0}");
        assert!(((b.yaw_rad - a.yaw_rad) / h - wm).abs() < 2e-2, "t {t0}");
    }
}

/// Counts, for every point of a grid over the rectangle, the 60 Hz frames whose
/// border-free region (paper footprint minus 64 px per side) contains it.
fn frames_per_point(spec: &MappingSpec, seed: u64) -> Vec<usize> {
    let traj = Trajectory::mapping(spec, seed).unwrap();
    let half_along = 0.5 * PAPER_FOOTPRINT_ALONG_M - PAPER_BORDER_ALONG_M;
    let half_across = 0.5 * PAPER_FOOTPRINT_ACROSS_M - PAPER_BORDER_ACROSS_M;
    let poses: Vec<RobotPose> = traj.frame_times(60.0, 1).iter().map(|&t| traj.pose_at(t)).collect();
    let (nx, ny) = (31, 47);
    let mut counts = Vec::new();
    for ix in 0..nx {
        for iy in 0..ny {
            let px = spec.min_m[0] + (spec.max_m[0] - spec.min_m[0]) * ix as f64 / (nx - 1) as f64;
            let py = spec.min_m[1] + (spec.max_m[1] - spec.min_m[1]) * iy as f64 / (ny - 1) as f64;
            let seen = poses
                .iter()
                .filter(|p| {
                    let (s, c) = p.yaw_rad.sin_cos();
                    let (dx, dy) = (px - p.x_m, py - p.y_m);
                    // Camera columns along the robot's forward axis.
                    let along = c * dx + s * dy;
                    let across = -s * dx + c * dy;
                    along.abs() <= half_along && across.abs() <= half_across
                })
                .count();
            counts.push(seen);
        }
    }
    counts
}

#[test]
fn mapping_sees_every_point_in_at_least_four_frames() {
    let spec = small_mapping();
    let counts = frames_per_point(&spec, 2);
    let min = counts.iter().copied().min().unwrap();
    assert!(min >= 4, "a point is seen in only {min} frames");
    // Negative control: lanes wider than the usable image leave gaps.
    let sparse = MappingSpec { lane_spacing_m: 0.03, ..spec };
    assert_eq!(frames_per_point(&sparse, 2).iter().copied().min(), Some(0));
}

#[test]
fn evaluation_stays_inside_its_area() {
    for (area, (min_m, max_m)) in paper_eval_areas().into_iter().enumerate() {
        for seed in 0..4 {
            let spec = EvalSpec { min_m, max_m, duration_s: 120.0, ..EvalSpec::default() };
            let traj = Trajectory::evaluation(&spec, seed).unwrap();
            // The wall avoidance keeps well clear of the edges, not just inside.
            let clearance = spec.wall_margin_m / 3.0;
            for (t, p) in sample(&traj, 0.01) {
                assert!(
                    p.x_m >= min_m[0] + clearance
                        && p.x_m <= max_m[0] - clearance
                        && p.y_m >= min_m[1] + clearance
                        && p.y_m <= max_m[1] - clearance,
                    "area {area} seed {seed} t {t}: {p:?}"
                );
            }
        }
    }
}

#[test]
fn evaluation_cruises_at_its_speed_after_accelerating_from_rest() {
    let spec = EvalSpec { min_m: [0.0, 0.0], max_m: [6.0, 6.0], ..EvalSpec::default() };
    let traj = Trajectory::evaluation(&spec, 11).unwrap();
    assert!((traj.duration_s() - spec.duration_s).abs() < 0.05, "{}", traj.duration_s());
    assert_eq!(traj.speed_at(0.0), 0.0);
    assert!(traj.speed_at(0.1) < 0.06);
    let ramp_s = spec.speed_m_s / spec.accel_m_s2;
    let end = traj.duration_s();
    for (t, _) in sample(&traj, 0.01) {
        let speed = traj.speed_at(t);
        // Between knots the cubic bends the speed on curves by ~1e-5 relative.
        assert!(speed <= spec.speed_m_s * (1.0 + 1e-4), "t {t}: {speed}");
        if t > ramp_s + 0.01 && t < end - ramp_s - 0.01 {
            assert!((speed - spec.speed_m_s).abs() < 1e-3, "t {t}: {speed}");
        }
    }
    assert!(traj.speed_at(end) == 0.0 && traj.speed_at(end - 0.05) < 0.03);
    // It does turn: the heading covers a wide range.
    let yaws: Vec<f64> = sample(&traj, 0.5).iter().map(|(_, p)| p.yaw_rad).collect();
    let spread = yaws.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
        - yaws.iter().cloned().fold(f64::INFINITY, f64::min);
    assert!(spread > PI, "{spread}");
}

#[test]
fn evaluation_is_deterministic_per_seed() {
    let spec = EvalSpec::default();
    let a = Trajectory::evaluation(&spec, 21).unwrap();
    let b = Trajectory::evaluation(&spec, 21).unwrap();
    let c = Trajectory::evaluation(&spec, 22).unwrap();
    let mut differs = 0;
    for i in 0..600 {
        let t = i as f64 * 0.1;
        let (pa, pb, pc) = (a.pose_at(t), b.pose_at(t), c.pose_at(t));
        assert_eq!(pa.x_m.to_bits(), pb.x_m.to_bits());
        assert_eq!(pa.y_m.to_bits(), pb.y_m.to_bits());
        assert_eq!(pa.yaw_rad.to_bits(), pb.yaw_rad.to_bits());
        if (pa.x_m - pc.x_m).hypot(pa.y_m - pc.y_m) > 0.01 {
            differs += 1;
        }
    }
    assert!(differs > 500, "{differs}");
}

#[test]
fn evaluation_by_length_and_velocity_consistency() {
    let spec = EvalSpec {
        length_m: Some(5.0),
        start_m: Some([1.0, 1.0]),
        start_yaw_rad: Some(0.5),
        ..EvalSpec::default()
    };
    let traj = Trajectory::evaluation(&spec, 4).unwrap();
    assert!((traj.path_length_m() - 5.0).abs() <= EVAL_KNOT_SPACING_M, "{}", traj.path_length_m());
    assert!((traj.distance_at(traj.duration_s()) - traj.path_length_m()).abs() < 1e-12);
    let start = traj.pose_at(0.0);
    assert_eq!((start.x_m, start.y_m, start.yaw_rad), (1.0, 1.0, 0.5));
    let h = 1e-5;
    for i in 1..100 {
        let t = traj.duration_s() * i as f64 / 100.0;
        let (p0, p1) = (traj.pose_at(t - h), traj.pose_at(t + h));
        let (v, w) = traj.velocity_at(t);
        assert!(((p1.x_m - p0.x_m) / (2.0 * h) - v[0]).abs() < 1e-6, "t {t}");
        assert!(((p1.y_m - p0.y_m) / (2.0 * h) - v[1]).abs() < 1e-6, "t {t}");
        assert!(((p1.yaw_rad - p0.yaw_rad) / (2.0 * h) - w).abs() < 1e-5, "t {t}");
        // The heading follows the direction of travel.
        assert!(
            (v[1].atan2(v[0]) - wrap(p1.yaw_rad))
                .abs()
                .min(TAU - (v[1].atan2(v[0]) - wrap(p1.yaw_rad)).abs())
                < 1e-3
        );
    }
}

fn wrap(a: f64) -> f64 {
    a - TAU * (a / TAU).round()
}

#[test]
fn pose_outside_the_run_is_clamped() {
    let traj = Trajectory::evaluation(&EvalSpec { duration_s: 5.0, ..EvalSpec::default() }, 1).unwrap();
    assert_eq!(traj.pose_at(-3.0), traj.pose_at(0.0));
    assert_eq!(traj.pose_at(f64::NAN), traj.pose_at(0.0));
    assert_eq!(traj.pose_at(1e9), traj.pose_at(traj.duration_s()));
    assert_eq!(traj.velocity_at(-1.0), ([0.0, 0.0], 0.0));
    assert_ne!(traj.pose_at(1.0), traj.pose_at(0.0));
}

#[test]
fn out_of_plane_wobble_is_bounded_and_off_by_default() {
    let base = EvalSpec { duration_s: 10.0, ..EvalSpec::default() };
    let flat = Trajectory::evaluation(&base, 1).unwrap();
    assert!((0..100).all(|i| {
        let p = flat.pose_at(i as f64 * 0.1);
        p.dz_m == 0.0 && p.pitch_rad == 0.0 && p.roll_rad == 0.0
    }));
    let wobble = Wobble {
        height_amplitude_m: 0.001,
        pitch_amplitude_rad: 0.01,
        roll_amplitude_rad: 0.02,
        ..Wobble::default()
    };
    let traj = Trajectory::evaluation(&EvalSpec { wobble, ..base }, 1).unwrap();
    let poses: Vec<RobotPose> = (0..1000).map(|i| traj.pose_at(i as f64 * 0.01)).collect();
    let peak = |f: fn(&RobotPose) -> f64| poses.iter().map(|p| f(p).abs()).fold(0.0, f64::max);
    assert!(peak(|p| p.dz_m) <= 0.001 && peak(|p| p.dz_m) > 0.0003);
    assert!(peak(|p| p.pitch_rad) <= 0.01 && peak(|p| p.pitch_rad) > 0.003);
    assert!(peak(|p| p.roll_rad) <= 0.02 && peak(|p| p.roll_rad) > 0.006);
    // The planar path does not depend on the out-of-plane wobble.
    assert_eq!(traj.pose_at(3.0).x_m, flat.pose_at(3.0).x_m);
}

#[test]
fn cells_and_paper_runs() {
    let cells = MappingSpec::default().paper_cells();
    assert_eq!(cells.len(), 36);
    let area: f64 = cells.iter().map(|c| (c.max_m[0] - c.min_m[0]) * (c.max_m[1] - c.min_m[1])).sum();
    assert!((area - 144.0).abs() < 1e-9);
    assert_eq!((cells[1].min_m, cells[6].min_m), ([2.0, 0.0], [0.0, 2.0]));
    let clipped = MappingSpec::default().cells([0.0, 0.0], [3.0, 2.0], 2.0).unwrap();
    assert_eq!(clipped.len(), 2);
    assert_eq!(clipped[1].max_m, [3.0, 2.0]);
    let runs = EvalSpec::default().paper_runs();
    assert_eq!(runs.len(), 12);
    let areas: Vec<f64> =
        runs.iter().map(|r| (r.max_m[0] - r.min_m[0]) * (r.max_m[1] - r.min_m[1])).collect();
    assert_eq!(areas[..4], [4.0; 4]);
    assert_eq!(areas[4..8], [36.0; 4]);
    assert_eq!(areas[8..], [144.0; 4]);
}

#[test]
fn frame_times_follow_fps_and_stride() {
    let traj = Trajectory::evaluation(&EvalSpec { duration_s: 2.0, ..EvalSpec::default() }, 1).unwrap();
    let times = traj.frame_times(60.0, 2);
    assert_eq!(times.len() as u64, traj.frame_count(60.0, 2));
    assert!((times[1] - 2.0 / 60.0).abs() < 1e-15);
    assert!(*times.last().unwrap() <= traj.duration_s());
    assert!(*times.last().unwrap() + 2.0 / 60.0 > traj.duration_s());
    assert!(traj.frame_times(0.0, 1).is_empty() && traj.frame_times(60.0, 0).is_empty());
}

fn field_of(err: SynthError) -> String {
    match err {
        SynthError::InvalidParameter { field, .. } => field,
        other => panic!("unexpected error {other}"),
    }
}

#[test]
fn validate_names_the_field() {
    let bad = MappingSpec { speed_m_s: -1.0, ..MappingSpec::default() };
    assert_eq!(field_of(bad.validate().unwrap_err()), "speed_m_s");
    assert_eq!(field_of(bad.validate_at("runs.mapping[0]").unwrap_err()), "runs.mapping[0].speed_m_s");
    assert_eq!(field_of(Trajectory::mapping(&bad, 0).unwrap_err()), "speed_m_s");
    let bad = MappingSpec { lane_spacing_m: 0.0, ..MappingSpec::default() };
    assert_eq!(field_of(bad.validate().unwrap_err()), "lane_spacing_m");
    let bad = MappingSpec { max_m: [0.0, 2.0], ..MappingSpec::default() };
    assert_eq!(field_of(bad.validate().unwrap_err()), "max_m[0]");
    let bad = MappingSpec {
        wobble: Wobble { heading_period_s: f64::NAN, ..Wobble::default() },
        ..MappingSpec::default()
    };
    assert_eq!(field_of(bad.validate_at("m").unwrap_err()), "m.wobble.heading_period_s");
    assert!(MappingSpec::default().validate().is_ok() && EvalSpec::default().validate().is_ok());

    let bad = EvalSpec { max_m: [1.0, 2.0], ..EvalSpec::default() };
    assert_eq!(field_of(bad.validate().unwrap_err()), "max_m[0]");
    let bad = EvalSpec { duration_s: 0.0, ..EvalSpec::default() };
    assert_eq!(field_of(bad.validate_at("runs.eval[2]").unwrap_err()), "runs.eval[2].duration_s");
    let bad = EvalSpec { length_m: Some(-1.0), ..EvalSpec::default() };
    assert_eq!(field_of(bad.validate().unwrap_err()), "length_m");
    let bad = EvalSpec { start_m: Some([5.0, 1.0]), ..EvalSpec::default() };
    assert_eq!(field_of(bad.validate().unwrap_err()), "start_m[0]");
    let bad = EvalSpec { wander_curvature_per_m: 10.0, ..EvalSpec::default() };
    assert_eq!(field_of(bad.validate().unwrap_err()), "wander_curvature_per_m");
    assert!(MappingSpec::default().cells([0.0, 0.0], [1.0, 1.0], 0.0).is_err());

    // Sizes that would abort on allocation, or take for ever, are refused before anything is
    // allocated (issue 14, items 5 to 7).
    let huge = MappingSpec { min_m: [0.0, 0.0], max_m: [1000.0, 1000.0], ..MappingSpec::default() };
    assert!(huge.validate_at("runs.mapping[0]").is_ok(), "ranges alone are fine");
    let e = huge.check_size_at("runs.mapping[0]").unwrap_err();
    let text = e.to_string();
    assert_eq!(field_of(e), "runs.mapping[0].max_m");
    assert!(text.contains("map a large area in cells (`cell_m`)"), "{text}");
    let fast = MappingSpec { speed_m_s: 1e6, ..MappingSpec::default() };
    assert_eq!(field_of(fast.validate().unwrap_err()), "speed_m_s");
    let fast = EvalSpec { speed_m_s: 1e300, ..EvalSpec::default() };
    assert_eq!(field_of(Trajectory::evaluation(&fast, 0).unwrap_err()), "speed_m_s");
    // The largest built-in runs stay well inside the bounds.
    let hall_cell = MappingSpec { min_m: [0.0, 0.0], max_m: [10.0, 10.0], ..MappingSpec::default() };
    assert!(hall_cell.validate().is_ok());
    let far = MappingSpec { min_m: [1e17, 0.0], max_m: [1e17 + 1e3, 1.0], ..MappingSpec::default() };
    assert_eq!(field_of(far.validate().unwrap_err()), "min_m[0]");
    assert_eq!(field_of(Trajectory::mapping(&huge, 0).unwrap_err()), "max_m");
}

#[test]
fn specs_round_trip_through_serde_and_refuse_unknown_fields() {
    let spec = EvalSpec { length_m: Some(3.0), ..EvalSpec::default() };
    let json = serde_json::to_string(&spec).unwrap();
    assert_eq!(serde_json::from_str::<EvalSpec>(&json).unwrap(), spec);
    let partial: MappingSpec = serde_json::from_str(r#"{"speed_m_s": 0.1}"#).unwrap();
    assert_eq!(partial, MappingSpec { speed_m_s: 0.1, ..MappingSpec::default() });
    assert!(serde_json::from_str::<MappingSpec>(r#"{"speed": 0.1}"#).is_err());
}
