//! The physics' accuracy contract (docs/performance.md, "The accuracy contract"): on each of the
//! contract's scenarios, the integrator is within its bounds against RK4 at a hundredth of
//! the step, and the harness itself is exact (fed its own scheme, the errors are zero).

use laneplay::accuracy::{self, CONTRACT, Errors, REFERENCE_SUBSTEPS};
use laneplay::scenario::Scenario;
use laneplay_tests::repo_root;

fn scenario(path: &str) -> Scenario {
    Scenario::from_file(&repo_root().join(path)).unwrap()
}

#[test]
fn the_harness_fed_its_own_scheme_finds_no_error() {
    for (path, duration) in CONTRACT {
        let r = accuracy::measure(&scenario(path), *duration, 1).unwrap();
        assert!(r.compared > 0, "{path}: nothing compared");
        assert_eq!(
            r.max,
            Errors::default(),
            "{path}: something besides the integrator moved a vehicle"
        );
    }
}

#[test]
fn the_scheme_keeps_the_contract_on_every_scenario() {
    for (path, duration) in CONTRACT {
        let r = accuracy::measure(&scenario(path), *duration, REFERENCE_SUBSTEPS).unwrap();
        assert!(
            !r.stopped_at_contact || r.until_s > 10.0,
            "{path}: contact at {} s",
            r.until_s
        );
        let bound = accuracy::bound(&r.scenario).unwrap_or_else(|| panic!("{path}: no bound"));
        assert!(
            r.max.within(&bound),
            "{path}: {:?} beyond the contract's {bound:?}",
            r.max
        );
    }
}
