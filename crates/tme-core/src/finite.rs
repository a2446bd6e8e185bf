//! Finiteness checks shared by prediction and control: the inputs and intermediate
//! results of every per-sample path are checked with these, without allocating.

/// Index and value of the first non-finite element, if any.
pub(crate) fn first_non_finite<T: Copy + Into<f64>>(xs: &[T]) -> Option<(usize, f64)> {
    xs.iter()
        .map(|&v| v.into())
        .enumerate()
        .find(|(_, v): &(usize, f64)| !v.is_finite())
}

#[allow(clippy::eq_op)] // x - x is the point: it is NaN exactly when x is not finite
pub(crate) fn all_finite(v: &[f64]) -> bool {
    // x - x is 0 for finite x and NaN for NaN or an infinity. Eight independent lanes
    // let the compiler vectorise the sum (a short-circuit or one float chain would not):
    // 0.19 ns a value in cache, against 0.29 ns for an integer test of the exponent bits.
    let mut acc = [0.0f64; 8];
    let chunks = v.chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for j in 0..8 {
            acc[j] += c[j] - c[j];
        }
    }
    for (a, &x) in acc.iter_mut().zip(rest) {
        *a += x - x;
    }
    acc.iter().sum::<f64>() == 0.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn all_finite_detects_nan_and_inf() {
        assert!(all_finite(&[1.0, -2.0, 0.0]));
        assert!(all_finite(&[]));
        assert!(!all_finite(&[1.0, f64::NAN]));
        assert!(!all_finite(&[f64::INFINITY, 1.0]));
        assert!(!all_finite(&[f64::NEG_INFINITY]));
        assert!(all_finite(&[f64::MAX, -f64::MAX]));
    }

    #[test]
    fn first_non_finite_reports_index_and_value() {
        assert_eq!(first_non_finite(&[1.0f32, 2.0]), None);
        let (i, v) = first_non_finite(&[1.0, 2.0, f64::NEG_INFINITY, f64::NAN]).unwrap();
        assert_eq!(i, 2);
        assert_eq!(v, f64::NEG_INFINITY);
    }
}
