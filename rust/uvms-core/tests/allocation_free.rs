//! The stepping path allocates nothing: a counting global allocator watches forward
//! dynamics and RK4 / semi-implicit Euler steps after the scratch has been built.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
use uvms_core::{dynamics, kinematics, Data, Integrator, Model, State, Stepper};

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
fn stepping_does_not_allocate() {
    for name in ["paper-planar", "paper-6dof"] {
        let model = Model::preset(name).unwrap();
        let mut stepper = Stepper::new(&model);
        let mut data = Data::new(&model);
        let q = [0.3, 1.2, -1.0];
        let mut s = State::from_eta(&[0.0; 6], &q, &vec![0.1; model.ndof()]);
        let tau = vec![5.0; model.ndof()];
        let mut out = vec![0.0; model.ndof()];
        let rot = s.attitude.to_rotation_matrix().into_inner();
        let before = ALLOCS.load(Ordering::SeqCst);
        for _ in 0..10 {
            kinematics::update(&model, &mut data, &s.position, &rot, s.q.as_slice());
            dynamics::forward(&model, &mut data, s.zeta.as_slice(), &tau, &mut out).unwrap();
            stepper
                .advance(&model, &mut s, &tau, 0.02, 4, Integrator::Rk4)
                .unwrap();
            stepper
                .step(&model, &mut s, &tau, 0.005, Integrator::SemiImplicitEuler)
                .unwrap();
        }
        let after = ALLOCS.load(Ordering::SeqCst);
        assert_eq!(
            after - before,
            0,
            "{name}: {} allocations while stepping",
            after - before
        );
    }
}
