//! The controller stack allocates nothing per step once built: reference generator (RK4 of
//! the redundancy resolution plus ζ̇_d), sliding-mode controller, thruster allocation and
//! the plant step, as a batched environment calls them.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
use uvms_core::control::{ClosedLoop, LoopConfig};
use uvms_core::paper::{scenario, Method, PaperSetup, Simulation};
use uvms_core::smc::SmcConfig;
use uvms_core::Model;

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn closed_loop_step_does_not_allocate() {
    for name in ["paper-planar", "paper-6dof"] {
        let base = Model::preset(name).unwrap();
        let setup = PaperSetup::new(&base);
        let (plant, nominal, start, mut state, traj, _) =
            scenario(&base, Simulation::Track, &setup).unwrap();
        let smc = SmcConfig::from_tuning(&nominal, &setup.smc, setup.k2_rule, setup.payload_bound)
            .unwrap();
        let mut cl = ClosedLoop::new(
            &plant,
            &nominal,
            setup.resolver(&nominal, Method::Proposed),
            smc,
            LoopConfig::default(),
        )
        .unwrap();
        cl.reset(&nominal, &start, &traj, 0.0).unwrap();
        cl.step(&plant, &nominal, &mut state, &traj).unwrap();
        let before = ALLOCS.load(Ordering::SeqCst);
        for _ in 0..50 {
            cl.step(&plant, &nominal, &mut state, &traj).unwrap();
        }
        let after = ALLOCS.load(Ordering::SeqCst);
        assert_eq!(after - before, 0, "{name}: {} allocations", after - before);
        assert!(state.is_finite());
    }
}
