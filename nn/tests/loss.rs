//! weighted_mse_grad against hand-computed values.

use nn::weighted_mse_grad;

#[test]
fn unweighted() {
    let pred = [1.0f32, 2.0, -1.0];
    let target = [2.0f32, 2.0, 1.0];
    let mut d = [9.0f32; 3];
    // errors t - p = (1, 0, 2): loss (1 + 0 + 4) / 2 = 2.5; d = -2 e / 2 = (-1, 0, -2)
    let loss = weighted_mse_grad(&pred, &target, None, 2.0, &mut d);
    assert_eq!(loss, 2.5);
    assert_eq!(d, [-1.0, 0.0, -2.0]);
}

#[test]
fn weighted() {
    let pred = [0.5f32, -0.5, 3.0, 0.0];
    let target = [1.5f32, 0.5, 1.0, 0.0];
    let w = [0.25f32, 1.0, 0.5, 7.0];
    let mut d = [0.0f32; 4];
    // errors (1, 1, -2, 0); w e^2 = (0.25, 1, 2, 0) sum 3.25 / 4
    let loss = weighted_mse_grad(&pred, &target, Some(&w), 4.0, &mut d);
    assert_eq!(loss, 0.8125);
    // d = -2 w e / 4 = (-0.125, -0.5, 0.5, 0)
    assert_eq!(d, [-0.125, -0.5, 0.5, 0.0]);
}

#[test]
#[should_panic(expected = "weights length")]
fn weight_length_checked() {
    weighted_mse_grad(&[0.0; 2], &[0.0; 2], Some(&[1.0]), 1.0, &mut [0.0; 2]);
}
