//! Tensor values: shapes and ranks checked against the declared model, f64 values
//! decoded and checked finite, covariances checked symmetric and positive definite.

use safetensors::tensor::TensorView;

use super::messages::{missing, shape_error, too_large};
use crate::error::{Error, FormatErrorKind as Kind};
use crate::limits::{MAX_RANK, SYMMETRY_RTOL};
use crate::parts::CpFactors;

/// Decodes little-endian f64 values, rejecting NaN and infinities.
pub(super) fn decode(name: &str, view: &TensorView<'_>) -> Result<Vec<f64>, Error> {
    let bytes = view.data();
    let mut out = Vec::with_capacity(bytes.len() / 8);
    for (i, chunk) in bytes.chunks_exact(8).enumerate() {
        let mut b = [0u8; 8];
        b.copy_from_slice(chunk);
        let v = f64::from_le_bytes(b);
        if !v.is_finite() {
            let mut index = vec![0usize; view.shape().len()];
            let mut rest = i;
            for (slot, &dim) in index.iter_mut().zip(view.shape()).rev() {
                if dim > 0 {
                    *slot = rest % dim;
                    rest /= dim;
                }
            }
            return Err(Error::format(
                Kind::NonFinite,
                Some(name.to_string()),
                format!(
                    "tensor `{name}`: expected finite values, found {v} at element {i} \
                     (index {index:?})"
                ),
            ));
        }
        out.push(v);
    }
    Ok(out)
}

/// Checks and decodes the factors `{prefix}.factor.{d}` of one CP tensor group of
/// shape (leading, R, I_d); a wrong leading dimension is reported as `lead_kind`.
pub(super) fn read_factors(
    prefix: &str,
    views: &[Option<TensorView<'_>>],
    input_shape: &[usize],
    leading: usize,
    lead_kind: Kind,
    lead_note: &str,
    why: &str,
) -> Result<CpFactors, Error> {
    let mut rank = 0usize;
    let mut factors = Vec::with_capacity(input_shape.len());
    for (d, (view, &dim)) in views.iter().zip(input_shape).enumerate() {
        let name = format!("{prefix}.factor.{d}");
        let view = view.as_ref().ok_or_else(|| missing(&name, why))?;
        let shape = view.shape();
        let expected_text = if d == 0 {
            format!("[{leading}, R, {dim}] with rank R >= 1")
        } else {
            format!("[{leading}, {rank}, {dim}] (rank {rank}, as in `{prefix}.factor.0`)")
        };
        if shape.len() != 3 || shape[2] != dim {
            return Err(shape_error(Kind::Shape, &name, expected_text, shape));
        }
        if shape[0] != leading {
            return Err(shape_error(
                lead_kind,
                &name,
                format!("{expected_text} ({lead_note})"),
                shape,
            ));
        }
        if d == 0 {
            rank = shape[1];
            if rank == 0 {
                return Err(shape_error(Kind::Shape, &name, expected_text, shape));
            }
            if rank > MAX_RANK {
                return Err(too_large(
                    Some(&name),
                    &format!("tensor `{name}`: rank"),
                    MAX_RANK,
                    rank,
                ));
            }
        } else if shape[1] != rank {
            return Err(shape_error(Kind::RankMismatch, &name, expected_text, shape));
        }
        factors.push(decode(&name, view)?);
    }
    Ok(CpFactors::new(leading, rank, input_shape.to_vec(), factors))
}

/// Checks and decodes a bias `name` of length `len`; a wrong length is reported as
/// `lead_kind`, with `note` saying where the length comes from.
pub(super) fn read_vector(
    name: &str,
    view: Option<&TensorView<'_>>,
    len: usize,
    lead_kind: Kind,
    note: &str,
    why: &str,
) -> Result<Vec<f64>, Error> {
    let view = view.ok_or_else(|| missing(name, why))?;
    let shape = view.shape();
    if shape.len() != 1 {
        return Err(shape_error(Kind::Shape, name, format!("[{len}]"), shape));
    }
    if shape[0] != len {
        return Err(shape_error(
            lead_kind,
            name,
            format!("[{len}] ({note})"),
            shape,
        ));
    }
    decode(name, view)
}

/// Checks that a covariance is `n x n` (n = D_out). Run on every covariance before the
/// load-work cap, so that a wrong shape is reported before the expensive checks.
pub(super) fn check_covariance_shape(
    name: &str,
    view: &TensorView<'_>,
    n: usize,
) -> Result<(), Error> {
    if view.shape() != [n, n] {
        return Err(shape_error(
            Kind::Shape,
            name,
            format!("[{n}, {n}] (n_outputs x n_outputs)"),
            view.shape(),
        ));
    }
    Ok(())
}

/// Decodes a covariance whose shape [`check_covariance_shape`] accepted, checks that it
/// is symmetric and positive definite, and returns its exactly symmetric part.
pub(super) fn read_covariance(
    name: &str,
    view: &TensorView<'_>,
    n: usize,
) -> Result<Vec<f64>, Error> {
    debug_assert_eq!(view.shape(), [n, n], "{name}: shape checked first");
    let mut s = decode(name, view)?;
    let scale = s.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for i in 0..n {
        for j in (i + 1)..n {
            let (a, b) = (s[i * n + j], s[j * n + i]);
            if (a - b).abs() > SYMMETRY_RTOL * scale {
                return Err(Error::format(
                    Kind::Covariance,
                    Some(name.to_string()),
                    format!(
                        "tensor `{name}`: expected a symmetric matrix (relative tolerance \
                         {SYMMETRY_RTOL:e}), found entry [{i}, {j}] = {a} but [{j}, {i}] = {b}"
                    ),
                ));
            }
            // Store the exact symmetric part, so later sums stay symmetric. Halving
            // first: a + b overflows for entries near f64::MAX.
            let mid = 0.5 * a + 0.5 * b;
            s[i * n + j] = mid;
            s[j * n + i] = mid;
        }
    }
    if !is_positive_definite(&s, n, scale) {
        return Err(Error::format(
            Kind::Covariance,
            Some(name.to_string()),
            format!(
                "tensor `{name}`: expected a positive definite matrix, found one whose \
                 Cholesky factorization fails or has a pivot below n * eps of its largest \
                 entry (singular to working precision)"
            ),
        ));
    }
    Ok(s)
}

/// Whether the symmetric `n x n` matrix `s` (row-major, largest absolute entry `scale`)
/// is numerically positive definite: the Cholesky factorization of `s / scale` succeeds
/// and every pivot (the square of a diagonal entry of its factor) exceeds `n * eps`.
///
/// - Dividing by the scale first makes the verdict the same for `2^k * s` at every
///   power of two that keeps the entries normal: the factorization of `s` itself
///   overflows above about 1e154 and underflows below 1e-154.
/// - The margin `n * eps` is the numerical-rank tolerance of LAPACK and
///   `numpy.linalg.matrix_rank` (largest singular value x size x eps): a matrix whose
///   smallest pivot is below it is singular to working precision, and whether its
///   factorization succeeds depends on the rounding of its last bits.
fn is_positive_definite(s: &[f64], n: usize, scale: f64) -> bool {
    if !(scale > 0.0 && scale.is_finite()) {
        return false;
    }
    let scaled: Vec<f64> = s.iter().map(|v| v / scale).collect();
    let matrix = nalgebra::DMatrix::from_row_slice(n, n, &scaled);
    let margin = n as f64 * f64::EPSILON;
    match matrix.cholesky() {
        None => false,
        Some(c) => {
            let l = c.l_dirty();
            (0..n).all(|i| {
                let d = l[(i, i)];
                d.is_finite() && d * d > margin
            })
        }
    }
}
