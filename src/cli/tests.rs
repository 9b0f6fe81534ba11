use clap::CommandFactory;

use super::parsers::{method_list, pose, shard};
use super::*;

#[test]
fn the_argument_types_are_consistent() {
    // clap checks every argument's parser against its field type here, not at build time.
    Cli::command().debug_assert();
}

#[test]
fn typed_flags_parse_and_refuse_nonsense() {
    assert_eq!(method_list("sift-sift, seg-sim-3").unwrap().0, [Method::SiftSift, Method::SegSim3]);
    assert_eq!(method_list("all").unwrap().0, Method::ALL);
    assert!(method_list("sift-sift,sift-sift").unwrap_err().contains("twice"));
    assert!(method_list("orb").unwrap_err().contains("orb"));
    assert_eq!(shard("1/4").unwrap(), Shard { index: 1, count: 4 });
    assert!(shard("4/4").is_err());
    let p = pose("0.5, -1, 90").unwrap();
    assert_eq!((p.x_m, p.y_m), (0.5, -1.0));
    assert!((p.yaw_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    for bad in ["1,2", "1,2,north", "nan,0,0", "1e17,0,0"] {
        assert!(pose(bad).is_err(), "{bad}");
    }
}
