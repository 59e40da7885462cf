//! The controller stack allocates nothing per step once built: reference generator (RK4 of
//! the redundancy resolution plus ζ̇_d), sliding-mode controller, thruster allocation and
//! the plant step, as a batched environment calls them.

use uvms_core::paper::{scenario, Method, PaperSetup, Simulation};
use uvms_core::Model;

mod common;
use common::{allocations_here, watch_this_thread};

#[test]
fn closed_loop_step_does_not_allocate() {
    common::assert_counting();
    // This thread's allocations only: the closed loop runs on the calling thread, and the
    // test harness's own threads allocated now and then on a loaded machine (2-4 stray
    // counts in slow runs, with the old code too).
    watch_this_thread();
    for name in ["paper-planar", "paper-6dof"] {
        let base = Model::preset(name).unwrap();
        let setup = PaperSetup::new(&base);
        let (plant, nominal, start, mut state, traj, _) =
            scenario(&base, Simulation::Track, &setup).unwrap();
        let mut cl = setup
            .controller
            .build(&plant, &nominal, Method::Proposed)
            .unwrap();
        cl.reset(&nominal, &start, &traj, 0.0).unwrap();
        cl.step(&plant, &nominal, &mut state, &traj).unwrap();
        let before = allocations_here();
        for _ in 0..50 {
            cl.step(&plant, &nominal, &mut state, &traj).unwrap();
        }
        let after = allocations_here();
        assert_eq!(after - before, 0, "{name}: {} allocations", after - before);
        assert!(state.is_finite());
    }
}
