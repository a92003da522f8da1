//! The one tolerance helper of the nn tests.
#![allow(dead_code)]

/// Assert `got` matches `want` element-wise: |got - want| <= rtol * max(|want|, floor) with
/// floor = 0.1 * max|want|: entries near zero are judged against a tenth of the tensor's scale
/// (a Q-value or gradient entry that is a sum cancelling to ~0 carries rounding noise of the
/// size of its terms, not of itself).
/// On failure, panics naming the worst index and both values.
pub fn assert_close<A: Into<f64> + Copy, B: Into<f64> + Copy>(what: &str, got: &[A], want: &[B], rtol: f64) {
    assert_eq!(got.len(), want.len(), "{what}: lengths differ");
    let scale = want.iter().map(|w| (*w).into().abs()).fold(0.0f64, f64::max);
    let floor = (0.1 * scale).max(1e-30);
    let mut worst = (0usize, 0.0f64);
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        let (g, w): (f64, f64) = ((*g).into(), (*w).into());
        let err = (g - w).abs() / w.abs().max(floor);
        if err.is_nan() || err > worst.1 {
            worst = (i, if err.is_nan() { f64::INFINITY } else { err });
        }
    }
    let (i, err) = worst;
    assert!(
        err <= rtol,
        "{what}: worst index {i}: got {} want {} (relative error {err:.3e} > {rtol:.1e}; {} values, max |want| {scale:.3e})",
        got[i].into(),
        want[i].into(),
        got.len()
    );
}
