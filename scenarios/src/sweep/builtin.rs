//! The named sweeps: `koala sweep --sweep NAME` (see `koala sweep --help` for the list).

use super::SweepAxis;

/// A named sweep: one or more fields varied together.
#[derive(Clone, Copy, Debug)]
pub struct BuiltinSweep {
    /// Its name, for `--sweep`.
    pub name: &'static str,
    /// What it asks.
    pub about: &'static str,
    /// `FIELD=v1,v2,…` specs, as for `--set`; the first is the x axis.
    pub sets: &'static [&'static str],
}

/// Every named sweep.
pub const BUILTIN_SWEEPS: &[BuiltinSweep] = &[
    BuiltinSweep {
        name: "speed",
        about: "evaluation speed 0.1 to 1.0 m/s: how fast can the robot drive (the paper: 0.3 m/s was the most without much motion blur); the path's limits scale with it, so every value drives the same path",
        // The yaw-rate limit scales with the speed and the lateral and path accelerations with
        // its square (from the defaults' 2 rad/s and 0.5 m/s² at 0.3 m/s), so the speed profile
        // keeps its shape and every value drives the same path at its own pace. With the
        // limits fixed, a small area's turns cap the speed: on ci-small's 0.5 m box a cruise
        // speed of 1.0 m/s drove at a median 0.10 m/s, as 0.3 m/s did.
        sets: &[
            "evaluation.path.speed_m_s=0.1,0.2,0.3,0.4,0.5,0.6,0.7,0.8,0.9,1.0",
            "evaluation.path.max_yaw_rate_rad_s=0.6667,1.3333,2.0,2.6667,3.3333,4.0,4.6667,5.3333,6.0,6.6667",
            "evaluation.path.max_lateral_accel_m_s2=0.05556,0.22222,0.5,0.88889,1.38889,2.0,2.72222,3.55556,4.5,5.55556",
            "evaluation.path.accel_m_s2=0.05556,0.22222,0.5,0.88889,1.38889,2.0,2.72222,3.55556,4.5,5.55556",
        ],
    },
    BuiltinSweep {
        name: "exposure",
        about: "exposure time 0.25 to 4 ms (longer: more blur; shorter: more noise)",
        sets: &["camera.timing.exposure_s=0.00025,0.0005,0.001,0.002,0.004"],
    },
    BuiltinSweep {
        name: "read-noise",
        about: "sensor read noise 0 to 40 e-",
        sets: &["camera.sensor.read_noise_e=0.0,2.5,5.0,10.0,20.0,40.0"],
    },
    BuiltinSweep {
        name: "wear",
        about: "floor wear on every evaluation run: faded granules 0 to 75 %, missing 0 to 20 %",
        sets: &[
            "wear.faded_fraction=0.0,0.15,0.3,0.5,0.75",
            "wear.missing_fraction=0.0,0.02,0.05,0.1,0.2",
            "evaluation.wear=true,true,true,true,true",
        ],
    },
    BuiltinSweep {
        name: "leds",
        about: "LEDs failing: 0 to 10 of the ring's 12 dark",
        sets: &["camera.leds.failed=0,2,4,6,8,10"],
    },
    BuiltinSweep {
        name: "height",
        about: "camera height change: the lens bobbing up to 0 to 8 mm off its calibrated height",
        sets: &["evaluation.path.wobble.height_amplitude_m=0.0,0.001,0.002,0.004,0.008"],
    },
    BuiltinSweep {
        name: "mocap-noise",
        about: "motion-capture noise in the map: 0.2 to 4 mm and 1 to 20 mrad (the map is rebuilt for each)",
        sets: &[
            "mocap.position_noise_m=0.0002,0.0004,0.001,0.002,0.004",
            "mocap.yaw_noise_rad=0.001,0.002,0.005,0.01,0.02",
        ],
    },
];

/// The named sweep's axes, or `None` for an unknown name.
pub fn builtin_sweep(name: &str) -> Option<(BuiltinSweep, Vec<SweepAxis>)> {
    let b = BUILTIN_SWEEPS.iter().find(|b| b.name == name)?;
    let axes = b.sets.iter().map(|s| SweepAxis::parse(s).expect("the built-in sweeps parse")).collect();
    Some((*b, axes))
}
