//! A rolling-shutter-aware refit of a frame's pose (not in the paper).
//!
//! A rolling shutter reads the rows out one after the other, so a moving robot sees each row
//! from a slightly different place: at 0.3 m/s with 480 rows read over 4.5 ms the frame is
//! sheared by 1.4 mm over its height. The paper's rigid fit takes the shear's rotation part
//! for a rotation of the camera: about 0.6° of yaw at 0.3 m/s on the paper's frame (see
//! `docs/experiments/paper-144m2-floor.md`). [`refit_rolling_shutter`] fits the pose together
//! with the robot's velocity over the readout instead:
//!
//! `point_in_world = R(θ) · point_in_camera + t + v · τ`,
//!
//! with `τ` the time a keypoint's row was read, relative to the row the pose is for (the
//! principal point's row), and `v` the robot's velocity in the world. Rotation during the
//! readout is not modelled: at the paper's turning rates it is a few milliradians, and its sign
//! follows the turn.

use crate::calibration::Pose2;

/// Fewest points the refit takes: 5 unknowns need at least 3 points; more keep the velocity
/// from following the keypoints' noise.
pub const ROLLING_SHUTTER_MIN_POINTS: usize = 6;
/// The fastest velocity over the readout the refit believes, m/s; a faster fit is a
/// degenerate one (rows too close together) and the rigid pose is kept.
pub const ROLLING_SHUTTER_MAX_SPEED_M_S: f64 = 5.0;
/// Gauss–Newton steps (the model is linear but for the rotation, which starts within a degree).
const STEPS: usize = 4;

/// The pose of `init`'s frame refitted with a velocity over the readout (see the module docs),
/// and that velocity, from matched points in the camera and the world and each point's read
/// time `row_time_s` relative to the pose's row. `None` (keep `init`) when there are fewer
/// than [`ROLLING_SHUTTER_MIN_POINTS`] points, the lengths differ, the read times do not spread
/// enough to tell the velocity apart, or the fit is not finite or faster than
/// [`ROLLING_SHUTTER_MAX_SPEED_M_S`].
pub fn refit_rolling_shutter(
    points_in_camera_m: &[[f64; 2]],
    points_in_world_m: &[[f64; 2]],
    row_time_s: &[f64],
    init: &Pose2,
) -> Option<(Pose2, [f64; 2])> {
    let n = points_in_camera_m.len();
    if n < ROLLING_SHUTTER_MIN_POINTS || points_in_world_m.len() != n || row_time_s.len() != n {
        return None;
    }
    // Unknowns x = [θ, tx, ty, vx, vy]; times scaled to milliseconds so that the normal
    // equations are well balanced (camera points are centimetres, times milliseconds).
    let scale = 1e3;
    let mut theta = init.rotation.angle();
    let mut t = [init.translation.x, init.translation.y];
    let mut v = [0.0f64; 2];
    for _ in 0..STEPS {
        let (s, c) = theta.sin_cos();
        let mut ata = nalgebra::Matrix5::<f64>::zeros();
        let mut atb = nalgebra::Vector5::<f64>::zeros();
        for ((p, w), &tau_s) in points_in_camera_m.iter().zip(points_in_world_m).zip(row_time_s) {
            let tau = tau_s * scale;
            let rp = [c * p[0] - s * p[1], s * p[0] + c * p[1]];
            let predicted = [rp[0] + t[0] + v[0] * tau, rp[1] + t[1] + v[1] * tau];
            let r = [w[0] - predicted[0], w[1] - predicted[1]];
            // d(R p)/dθ = [−(R p)_y, (R p)_x].
            let rows = [[-rp[1], 1.0, 0.0, tau, 0.0], [rp[0], 0.0, 1.0, 0.0, tau]];
            for (row, res) in rows.iter().zip(r) {
                let a = nalgebra::Vector5::from_row_slice(row);
                ata += a * a.transpose();
                atb += a * res;
            }
        }
        let step = ata.cholesky()?.solve(&atb);
        if !step.iter().all(|x| x.is_finite()) {
            return None;
        }
        theta += step[0];
        t = [t[0] + step[1], t[1] + step[2]];
        v = [v[0] + step[3], v[1] + step[4]];
    }
    let v_m_s = [v[0] * scale, v[1] * scale];
    let speed = v_m_s[0].hypot(v_m_s[1]);
    if !(speed.is_finite() && speed <= ROLLING_SHUTTER_MAX_SPEED_M_S && theta.is_finite()) {
        return None;
    }
    Some((Pose2::new(nalgebra::Vector2::new(t[0], t[1]), theta), v_m_s))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points of a frame read row by row while the robot moves: the refit recovers the pose
    /// at the reference row and the velocity, where the rigid fit is off by the shear.
    #[test]
    fn recovers_the_pose_and_velocity_of_a_sheared_frame() {
        let truth = Pose2::new(nalgebra::Vector2::new(3.2, -1.4), 0.7);
        let v = [0.3 * 0.7f64.cos(), 0.3 * 0.7f64.sin()];
        let line_s = 9.45e-6;
        let m_per_row = 0.028 / 480.0;
        let (mut cam, mut world, mut tau) = (Vec::new(), Vec::new(), Vec::new());
        for i in 0..40 {
            let x = -0.02 + 0.001 * ((i * 7) % 40) as f64;
            let y = -0.01 + 0.0005 * ((i * 13) % 40) as f64;
            // Image rows grow downwards, camera y upwards: a lower row is read later.
            let t = (-y / m_per_row) * line_s;
            let p = truth.transform_point(&nalgebra::Point2::new(x, y));
            cam.push([x, y]);
            world.push([p.x + v[0] * t, p.y + v[1] * t]);
            tau.push(t);
        }
        let rigid = crate::geometry::fit_euclidean(&cam, &world).unwrap();
        let rigid_err = (rigid.rotation.angle() - 0.7).abs().to_degrees();
        assert!(rigid_err > 0.2, "the shear should bias the rigid fit: {rigid_err}°");
        let (pose, vel) = refit_rolling_shutter(&cam, &world, &tau, &rigid).unwrap();
        assert!((pose.rotation.angle() - 0.7).abs() < 1e-9, "{}", pose.rotation.angle());
        assert!((pose.translation.vector - truth.translation.vector).norm() < 1e-9);
        assert!((vel[0] - v[0]).abs() < 1e-6 && (vel[1] - v[1]).abs() < 1e-6, "{vel:?}");
    }

    #[test]
    fn keeps_the_rigid_pose_when_the_rows_cannot_tell_the_velocity() {
        let pose = Pose2::new(nalgebra::Vector2::new(1.0, 2.0), 0.1);
        let cam: Vec<[f64; 2]> = (0..10).map(|i| [0.001 * i as f64, 0.0]).collect();
        let world: Vec<[f64; 2]> = cam
            .iter()
            .map(|c| pose.transform_point(&nalgebra::Point2::new(c[0], c[1])))
            .map(|p| [p.x, p.y])
            .collect();
        // Every point on one row: the velocity is undetermined.
        assert!(refit_rolling_shutter(&cam, &world, &[0.0; 10], &pose).is_none());
        assert!(refit_rolling_shutter(&cam[..3], &world[..3], &[0.0, 1e-3, 2e-3], &pose).is_none());
        assert!(refit_rolling_shutter(&cam, &world[..9], &[0.0; 10], &pose).is_none());
    }
}
