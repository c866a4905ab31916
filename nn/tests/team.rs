//! Two threads (a workspace with a team) give the same bits as one, for every pass, at the
//! paper's batch and at odd ones.

mod common;
use common::*;
use nn::{Activation, Adam, MlpSpec, PairWorker, Workspace};
use std::sync::Arc;

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn every_pass_on_two_threads_is_the_one_thread_pass_to_the_bit() {
    let team = Arc::new(PairWorker::new());
    let odd = MlpSpec { sizes: vec![7, 70, 45, 3], hidden: Activation::Tanh, output: Activation::Identity };
    for (spec, batch) in
        [(MlpSpec::deep(6, Activation::Tanh), 32), (MlpSpec::deep(7, Activation::Identity), 19), (odd, 24)]
    {
        let (mut one, mut two) = (random_mlp(spec.clone(), 5), random_mlp(spec.clone(), 5));
        let (mut adam1, mut adam2) = (Adam::new(spec.num_params()), Adam::new(spec.num_params()));
        let (mut ws1, mut ws2) = (Workspace::new(), Workspace::new());
        ws2.set_team(Some(team.clone()));
        for step in 0..3 {
            let x = random_vec(&mut rng(10 + step), batch * spec.inputs(), 1.0);
            let c = random_vec(&mut rng(20 + step), batch * spec.outputs(), 1.0);
            let y1 = one.forward(&x, batch, &mut ws1).to_vec();
            let y2 = two.forward(&x, batch, &mut ws2).to_vec();
            assert_eq!(bits(&y1), bits(&y2), "forward {:?}", spec.sizes);
            let (mut g1, mut g2) = (vec![0.0; spec.num_params()], vec![0.0; spec.num_params()]);
            let (mut d1, mut d2) = (vec![0.0; x.len()], vec![0.0; x.len()]);
            one.backward(&mut ws1, &c, &mut g1, Some(&mut d1));
            two.backward(&mut ws2, &c, &mut g2, Some(&mut d2));
            assert_eq!((bits(&g1), bits(&d1)), (bits(&g2), bits(&d2)), "backward {:?}", spec.sizes);
            two.backward_input(&mut ws2, &c, &mut d2);
            assert_eq!(bits(&d1), bits(&d2), "backward_input");
            one.backward_adam(&mut ws1, &c, &mut adam1, 1e-3, None);
            two.backward_adam(&mut ws2, &c, &mut adam2, 1e-3, None);
            assert_eq!(bits(one.params()), bits(two.params()), "backward_adam {:?}", spec.sizes);
            assert_eq!((bits(&adam1.m), bits(&adam1.v)), (bits(&adam2.m), bits(&adam2.v)));
        }
    }
}
