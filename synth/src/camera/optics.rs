//! Lens and illumination models on normalised image coordinates `(x_n, y_n)`: the tangent of
//! the ray angle along image columns and image rows (rows grow downwards). They are physical
//! angles, so the distortion and the LED pattern stay radially symmetric even though the
//! output pixels are anisotropic.

use super::config::{LedRingConfig, OpticsConfig};

/// Fixed-point iterations of the undistortion (converges to < 1e-12 for the default lens).
const UNDISTORT_ITERATIONS: usize = 40;

/// Brown-Conrady distortion: ideal normalised coordinates to distorted ones.
pub(crate) fn distort(optics: &OpticsConfig, [x, y]: [f64; 2]) -> [f64; 2] {
    let r2 = x * x + y * y;
    let radial = 1.0 + r2 * (optics.k1 + r2 * (optics.k2 + r2 * optics.k3));
    let xd = x * radial + 2.0 * optics.p1 * x * y + optics.p2 * (r2 + 2.0 * x * x);
    let yd = y * radial + optics.p1 * (r2 + 2.0 * y * y) + 2.0 * optics.p2 * x * y;
    [xd, yd]
}

/// Inverse of [`distort`] by fixed-point iteration (the OpenCV `undistortPoints` scheme).
pub(crate) fn undistort(optics: &OpticsConfig, [xd, yd]: [f64; 2]) -> [f64; 2] {
    let (mut x, mut y) = (xd, yd);
    for _ in 0..UNDISTORT_ITERATIONS {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (optics.k1 + r2 * (optics.k2 + r2 * optics.k3));
        let dx = 2.0 * optics.p1 * x * y + optics.p2 * (r2 + 2.0 * x * x);
        let dy = optics.p1 * (r2 + 2.0 * y * y) + 2.0 * optics.p2 * x * y;
        if radial.abs() < 1e-9 {
            break;
        }
        x = (xd - dx) / radial;
        y = (yd - dy) / radial;
    }
    [x, y]
}

/// Lens relative illumination: cos⁴ of the field angle times `1 − extra · (r / r_corner)²`.
pub(crate) fn vignetting(optics: &OpticsConfig, [x, y]: [f64; 2], r_corner: f64) -> f64 {
    let r2 = x * x + y * y;
    let cos2 = 1.0 / (1.0 + r2);
    let rel = if r_corner > 0.0 { r2 / (r_corner * r_corner) } else { 0.0 };
    cos2 * cos2 * (1.0 - optics.extra_vignetting * rel)
}

/// Positions of the LEDs in the camera floor frame (x along image columns, y against image
/// rows), metres.
pub(crate) fn led_positions(leds: &LedRingConfig) -> Vec<[f64; 2]> {
    (0..leds.count)
        .map(|i| {
            let a = leds.phase_rad + std::f64::consts::TAU * f64::from(i) / f64::from(leds.count);
            [leds.radius_m * a.cos(), leds.radius_m * a.sin()]
        })
        .collect()
}

/// Positions of the LEDs that light ([`led_positions`] without the `failed` first ones).
pub(crate) fn lit_led_positions(leds: &LedRingConfig) -> Vec<[f64; 2]> {
    led_positions(leds).split_off(leds.failed.min(leds.count) as usize)
}

/// LED-ring irradiance at a floor point (camera floor frame, metres), up to the factor I₀:
/// `E = Σ cosᵐθᵢ · cos φᵢ / dᵢ²` with both cosines `h_led / dᵢ` for a horizontal floor and
/// LEDs pointing straight down.
pub(crate) fn led_irradiance(leds: &LedRingConfig, positions: &[[f64; 2]], h_led_m: f64, p: [f64; 2]) -> f64 {
    positions
        .iter()
        .map(|l| {
            let (dx, dy) = (p[0] - l[0], p[1] - l[1]);
            let d2 = dx * dx + dy * dy + h_led_m * h_led_m;
            let cos = h_led_m / d2.sqrt();
            cos.powf(leds.beam_exponent) * cos / d2
        })
        .sum()
}

/// Specular lobe of the ring's mirror images: each LED at height `h_led` seen by a lens at
/// height `h` in a horizontal mirror appears at floor point `l · h / (h + h_led)`, i.e. at an
/// image angle of atan(R / 2h) when both heights agree. Each lobe is a Gaussian of standard
/// deviation `sigma_m` on the floor with peak 1.
pub(crate) fn glare_lobe(positions: &[[f64; 2]], h_m: f64, h_led_m: f64, sigma_m: f64, p: [f64; 2]) -> f64 {
    let s = h_m / (h_m + h_led_m);
    let inv = 1.0 / (2.0 * sigma_m * sigma_m);
    positions
        .iter()
        .map(|l| {
            let (dx, dy) = (p[0] - l[0] * s, p[1] - l[1] * s);
            (-(dx * dx + dy * dy) * inv).exp()
        })
        .sum()
}

/// Object-side diameter of the circle of confusion on the floor, metres, for a lens focused at
/// `focus_m` looking at a plane at `distance_m` (thin lens): the sensor-side blur
/// `c = A f |s − s₀| / (s (s₀ − f))` divided by the magnification `f / (s − f)`.
pub(crate) fn defocus_diameter_on_floor_m(optics: &OpticsConfig, focus_m: f64, distance_m: f64) -> f64 {
    let f = optics.focal_length_m;
    let aperture = f / optics.f_number;
    if distance_m <= f || focus_m <= f {
        return 0.0;
    }
    let c_sensor = aperture * f * (distance_m - focus_m).abs() / (distance_m * (focus_m - f));
    c_sensor * (distance_m - f) / f
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undistort_inverts_distort() {
        let optics = OpticsConfig::default();
        for &p in &[[0.0, 0.0], [0.3, -0.2], [-0.56, 0.31], [0.1, 0.3]] {
            let d = distort(&optics, p);
            let back = undistort(&optics, d);
            assert!((back[0] - p[0]).abs() < 1e-10 && (back[1] - p[1]).abs() < 1e-10, "{p:?} -> {back:?}");
        }
        // The default lens does distort: the corner moves by more than a pixel (1/562 in x_n).
        let d = distort(&optics, [0.56, 0.31]);
        assert!((d[0] - 0.56).abs() > 1.0 / 562.0);
    }

    #[test]
    fn defocus_matches_the_notes() {
        // f = 3.04 mm, F2.0, focused at 44 mm: 1 mm further away blurs by ≈ 2.5 µm on the
        // sensor, i.e. ≈ 2.5 µm / magnification on the floor.
        let optics = OpticsConfig::default();
        let floor_d = defocus_diameter_on_floor_m(&optics, 0.044, 0.045);
        let magnification = 3.04e-3 / (0.045 - 3.04e-3);
        let sensor_d = floor_d * magnification;
        assert!((sensor_d - 2.5e-6).abs() < 0.1e-6, "sensor CoC {sensor_d}");
        assert_eq!(defocus_diameter_on_floor_m(&optics, 0.044, 0.044), 0.0);
    }

    #[test]
    fn glare_sits_at_half_the_ring_radius() {
        let leds = LedRingConfig { count: 1, ..LedRingConfig::default() };
        let pos = led_positions(&leds);
        let h = 0.044;
        let at = |x: f64| glare_lobe(&pos, h, h, 1e-3, [x, 0.0]);
        let half = leds.radius_m / 2.0;
        assert!((at(half) - 1.0).abs() < 1e-12);
        assert!(at(half) > at(half + 5e-4) && at(half) > at(half - 5e-4));
    }
}
