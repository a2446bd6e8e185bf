//! A counting global allocator shows that a successful `tme_predictor_predict` and
//! `tme_controller_step` allocate nothing (the boundary's `catch_unwind` included).

mod common;

use common::*;
use tme_capi::*;
use tme_testkit::{allocations, model_file, Counting, Rng, Spec};

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn the_counter_sees_allocations_and_failures_are_counted() {
    let before = allocations();
    let v = std::hint::black_box(vec![1u8; 100]);
    assert!(allocations() > before);
    drop(v);
    // A failed call builds its message: the counter sees that too.
    let bytes = model_file(&Spec::small_tme()).to_bytes();
    let mut p = Pred::from_bytes(&bytes).unwrap();
    let mut y = vec![0.0; p.n_outputs()];
    let before = allocations();
    assert_eq!(p.predict(&[0.0], &mut y), TME_E_LENGTH);
    assert!(allocations() > before);
}

#[test]
fn predict_allocates_nothing() {
    for kind in ["tme", "trr", "tlr"] {
        let spec = Spec {
            kind,
            n_experts: if kind == "trr" { 1 } else { 3 },
            expert_ranks: vec![2, 1, 2],
            input_shape: vec![8, 40],
            ..Spec::small_tme()
        };
        let bytes = model_file(&spec).to_bytes();
        let mut p = Pred::from_bytes(&bytes).unwrap();
        let xs: Vec<Vec<f64>> = (0..10).map(|i| Rng::new(i).vec(p.n_inputs())).collect();
        let mut y = vec![0.0; p.n_outputs()];
        let before = allocations();
        for i in 0..2000 {
            assert_eq!(p.predict(&xs[i % xs.len()], &mut y), TME_OK);
            // SAFETY: a live predictor.
            let n = unsafe { tme_predictor_n_inputs(p.0) + tme_predictor_n_outputs(p.0) };
            assert_eq!(n, xs[0].len() + y.len());
        }
        let during = allocations() - before;
        assert_eq!(
            during, 0,
            "{kind}: {during} allocations in 2000 predictions"
        );
        assert!(y.iter().all(|v| v.is_finite()));
    }
}

#[test]
fn step_allocates_nothing() {
    let bytes = control_model().to_bytes();
    let mut c = Ctl::new(&bytes, CONFIG).unwrap();
    let n = control_spec().n_inputs();
    let frames: Vec<Vec<f64>> = (0..10).map(|i| Rng::new(i).scaled_vec(n, 2.0)).collect();
    let mut cmd = POISON;
    let before = allocations();
    for i in 0..5000 {
        assert_eq!(
            c.step(&frames[i % frames.len()], i % 300 > 150, &mut cmd),
            TME_OK
        );
    }
    let during = allocations() - before;
    assert_eq!(during, 0, "{during} allocations in 5000 steps");
    assert_eq!(cmd.valid, 1);
}
