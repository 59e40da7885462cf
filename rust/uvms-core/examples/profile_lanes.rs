//! Time the lane kernel of in-plane forward dynamics against the scalar code, in one
//! process, rounds interleaved: `cargo run --release --example profile_lanes -- [rounds]
//! [model]`. Prints ns per environment evaluation (`planar::update` + `planar::forward`)
//! for the scalar loop and for each instruction set, and their ratios per round.
use std::hint::black_box;
use std::time::Instant;
use uvms_core::dynamics::planar;
use uvms_core::dynamics::planar_lanes::{self, LaneData, LaneModel, LaneVehicle};
use uvms_core::lanes::{self, F64s, LANES};
use uvms_core::model::Variation;
use uvms_core::{Data, Model};

const GROUPS: usize = 128;

/// One lane group's inputs: vehicle pose, q, ζ, τ.
type GroupInput = (LaneVehicle, Vec<F64s>, Vec<F64s>, Vec<F64s>);
const REPS: usize = 40;

fn main() {
    let rounds: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(5);
    let name = std::env::args()
        .nth(2)
        .unwrap_or_else(|| "paper-planar".into());
    let base = Model::preset(&name).unwrap();
    let n = base.ndof();
    let nj = base.njoints();
    // Eight payloads, one per lane; states spread over the joint ranges.
    let models: Vec<Model> = (0..LANES)
        .map(|l| {
            let mut m = base.clone();
            let mass = l as f64;
            let v = Variation {
                payload_mass: mass,
                payload_volume: mass / 4000.0,
                ..Variation::default()
            };
            m.apply_variation(&base, &v);
            m
        })
        .collect();
    let lm = LaneModel::pack(std::array::from_fn(|l| &models[l])).unwrap();
    let value = |g: usize, l: usize, k: usize| ((g * 31 + l * 7 + k * 3) % 17) as f64 / 17.0 - 0.5;
    let pitch = |g: usize, l: usize| 0.3 * value(g, l, 99);
    let q = |g, l, k| 2.0 * value(g, l, k);
    let zeta = |g, l, k| value(g, l, k + 10);
    let tau = |g, l, k| 100.0 * value(g, l, k + 20);

    let scalar_round = || {
        let mut data = Data::new(&base);
        let mut out = vec![0.0; n];
        let (mut qs, mut zs, mut ts) = (vec![0.0; nj], vec![0.0; n], vec![0.0; n]);
        let t0 = Instant::now();
        for _ in 0..REPS {
            for g in 0..GROUPS {
                for (l, m) in models.iter().enumerate() {
                    let th: f64 = pitch(g, l);
                    let (s, c) = th.sin_cos();
                    let rot = nalgebra::Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c);
                    qs.iter_mut().enumerate().for_each(|(k, x)| *x = q(g, l, k));
                    zs.iter_mut()
                        .enumerate()
                        .for_each(|(k, x)| *x = zeta(g, l, k));
                    ts.iter_mut()
                        .enumerate()
                        .for_each(|(k, x)| *x = tau(g, l, k));
                    let pos = nalgebra::Vector3::new(0.0, 0.0, 5.0);
                    planar::update(m, &mut data, &pos, &rot, &qs);
                    planar::forward(m, &mut data, &zs, &ts, &mut out).unwrap();
                    black_box(&out);
                }
            }
        }
        t0.elapsed().as_secs_f64() * 1e9 / (REPS * GROUPS * LANES) as f64
    };
    let lane_round = |isa: &str| {
        let mut data = LaneData::new(&lm);
        let mut out = vec![F64s::splat(0.0); n];
        // Inputs per group, prepared outside the timed loop as the scalar one prepares them
        // inside it (a few loads: negligible next to the dynamics).
        let inputs: Vec<GroupInput> = (0..GROUPS)
            .map(|g| {
                let th = F64s::from_fn(|l| pitch(g, l));
                let (s, c) = (
                    F64s::from_fn(|l| th.0[l].sin()),
                    F64s::from_fn(|l| th.0[l].cos()),
                );
                let vehicle = LaneVehicle {
                    px: F64s::splat(0.0),
                    pz: F64s::splat(5.0),
                    r00: c,
                    r02: s,
                    r20: -s,
                    r22: c,
                };
                let qv: Vec<F64s> = (0..nj).map(|k| F64s::from_fn(|l| q(g, l, k))).collect();
                let zv: Vec<F64s> = (0..n).map(|k| F64s::from_fn(|l| zeta(g, l, k))).collect();
                let tv: Vec<F64s> = (0..n).map(|k| F64s::from_fn(|l| tau(g, l, k))).collect();
                (vehicle, qv, zv, tv)
            })
            .collect();
        // The whole timed loop inside one dispatch, as the batch will run a chunk.
        struct Loop<'a> {
            lm: &'a LaneModel,
            data: &'a mut LaneData,
            out: &'a mut [F64s],
            inputs: &'a [GroupInput],
        }
        impl pulp::WithSimd for Loop<'_> {
            type Output = ();
            #[inline(always)]
            fn with_simd<S: pulp::Simd>(self, _: S) {
                for _ in 0..REPS {
                    for (vehicle, q, zeta, tau) in self.inputs {
                        let failed = planar_lanes::Evaluate {
                            model: self.lm,
                            data: &mut *self.data,
                            vehicle,
                            q,
                            zeta,
                            tau,
                            out: &mut *self.out,
                        }
                        .run();
                        assert!(!failed.any());
                        black_box(&*self.out);
                    }
                }
            }
        }
        let t0 = Instant::now();
        let op = Loop {
            lm: &lm,
            data: &mut data,
            out: &mut out,
            inputs: &inputs,
        };
        lanes::dispatch_as(isa, op).unwrap();
        t0.elapsed().as_secs_f64() * 1e9 / (REPS * GROUPS * LANES) as f64
    };
    let isas = lanes::instruction_sets();
    println!("{name}: ns per environment evaluation (update + forward); scalar / lanes");
    for r in 0..rounds {
        let s = scalar_round();
        let mut line = format!("round {r}: scalar {s:.1}");
        for isa in &isas {
            let t = lane_round(isa);
            line += &format!(" | {isa} {t:.1} ({:.2}x)", s / t);
        }
        println!("{line}");
    }
}
