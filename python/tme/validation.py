"""Shared plumbing of the tme estimators: parameter checks, tensor-shaped input,
the rescaling of data too large for float64 arithmetic and the finiteness of
predictions.

Every estimator flattens its samples to (n, P) in C order and keeps the tensor shape
in ``input_shape_``; this module is the one place that decides what X may look like,
and what a prediction that leaves the float64 range raises.
"""

from __future__ import annotations

import functools
import numbers
import warnings
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray
from sklearn.exceptions import ConvergenceWarning
from sklearn.utils.validation import (
    check_is_fitted,
    validate_data,
)
from threadpoolctl import threadpool_limits

from .exceptions import InputError

F = TypeVar("F", bound=Callable[..., Any])

#: Largest float64 whose square is finite: sqrt(max float64), about 1.34e154.
SQRT_MAX_FLOAT = float(np.sqrt(np.finfo(np.float64).max))
#: Data of magnitude up to 2**SAFE_EXPONENT (about 3.4e38) are fitted as they are.
#: A fit forms sums of products of two to four values (second moments, Gram
#: matrices, their SVDs, L-BFGS curvature pairs): from such data these stay below
#: the float64 maximum (about 2**1024) for any n * P below 2**250. Above it they
#: may not (squares overflow from SQRT_MAX_FLOAT on, and an SVD of them fails to
#: converge), so the data are first divided by a power of two, which is exact.
SAFE_EXPONENT = 128


def single_blas_thread(fit: F) -> F:
    """Run ``fit`` with one BLAS thread, restoring the estimator if it fails.

    The fits are many small dense products (a few hundred rows and columns);
    on a 2-core machine BLAS threads made them 5-10x slower (docs/benchmarks.md).
    """

    @functools.wraps(fit)
    def wrapper(self: Any, *args: Any, **kwargs: Any) -> Any:
        # A fit that fails leaves the estimator as it was (fitted or not), never
        # half-fitted with some new attributes beside the old ones.
        state = dict(self.__dict__)
        try:
            with threadpool_limits(limits=1, user_api="blas"):
                return fit(self, *args, **kwargs)
        except BaseException:
            self.__dict__.clear()
            self.__dict__.update(state)
            raise

    return wrapper  # type: ignore[return-value]


def check_int(name: str, value: Any, minimum: int) -> int:
    """Return ``value`` as int, or raise ValueError naming the parameter."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(
            f"{name} must be an integer >= {minimum}; found {value!r} "
            f"of type {type(value).__name__}"
        )
    if value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}; found {value}")
    return int(value)


def check_n_jobs(n_jobs: Any) -> int | None:
    """``n_jobs`` as joblib takes it: None, or a non-zero integer (-1 all cores)."""
    if n_jobs is None:
        return None
    if (
        isinstance(n_jobs, bool)
        or not isinstance(n_jobs, numbers.Integral)
        or n_jobs == 0
    ):
        raise ValueError(
            "n_jobs must be None or a non-zero integer (-1: all cores); "
            f"found {n_jobs!r}"
        )
    return int(n_jobs)


def check_float(name: str, value: Any, minimum: float, *, strict: bool) -> float:
    """Return ``value`` as float, or raise ValueError naming the parameter."""
    bound = f"> {minimum}" if strict else f">= {minimum}"
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(
            f"{name} must be a real number {bound}; found {value!r} "
            f"of type {type(value).__name__}"
        )
    value = float(value)
    if not np.isfinite(value) or value < minimum or (strict and value == minimum):
        raise ValueError(f"{name} must be a finite number {bound}; found {value}")
    return value


def check_input_shape(value: Any) -> tuple[int, ...] | None:
    """Validate the ``input_shape`` parameter: None or a sequence of positive ints."""
    if value is None:
        return None
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        value = (value,)
    if not isinstance(value, Sequence) or isinstance(value, str) or not value:
        raise ValueError(
            "input_shape must be None or a non-empty sequence of positive "
            f"integers; found {value!r}"
        )
    return tuple(check_int("input_shape entries", v, 1) for v in value)


def check_rank(name: str, value: Any, n: int | None = None) -> list[int]:
    """A rank parameter: one int, or (when ``n`` is given) one int per group."""
    if n is not None and isinstance(value, Sequence) and not isinstance(value, str):
        if len(value) != n:
            raise ValueError(
                f"{name} must be an int or a sequence of {n} ints (one per "
                f"expert); found a sequence of length {len(value)}"
            )
        return [check_int(name, v, 1) for v in value]
    rank = check_int(name, value, 1)
    return [rank] * (1 if n is None else n)


def validate_X(
    est: Any, X: Any, *, fit: bool, y: Any = None, **kwargs: Any
) -> tuple[NDArray[np.float64], Any]:
    """Check X (and y when fitting) and flatten the samples to (n, P).

    Accepts X of shape (n, I_1, ..., I_D), or (n, P) with ``P = prod(input_shape)``.
    When fitting, sets ``est.input_shape_`` and refuses 0 samples. When predicting,
    accepts 0 samples (the result has 0 rows) and raises :class:`tme.InputError`
    for a NaN or infinite value, worded as :class:`tme.Predictor` words it.
    Returns ``(X2d, y)``.
    """
    tensor_shape: tuple[int, ...] | None = None
    if isinstance(X, list | tuple):
        X = np.asarray(X)  # nested lists of samples: array_like tensors
    caller_shape = getattr(X, "shape", None)
    if isinstance(X, np.ndarray) and X.ndim >= 3:
        tensor_shape = tuple(X.shape[1:])
        # not reshape(n, -1): with n = 0 the -1 is ambiguous and numpy refuses
        X = X.reshape(X.shape[0], int(np.prod(tensor_shape)))
    if fit:
        if caller_shape is not None and len(caller_shape) >= 1:
            check_has_samples(f"{type(est).__name__}.fit", caller_shape)
        shape_param = check_input_shape(est.input_shape)
        X2, y = validate_data(est, X, y, reset=True, dtype=np.float64, **kwargs)
        p = X2.shape[1]
        if shape_param is not None:
            if int(np.prod(shape_param)) != p:
                raise ValueError(
                    f"input_shape={shape_param} holds {int(np.prod(shape_param))} "
                    f"values per sample, but X has {p} features"
                )
            if tensor_shape is not None and tensor_shape != shape_param:
                raise ValueError(
                    f"X has samples of shape {tensor_shape}, but "
                    f"input_shape={shape_param}"
                )
            est.input_shape_ = shape_param
        else:
            est.input_shape_ = tensor_shape if tensor_shape is not None else (p,)
        return X2, y
    check_is_fitted(est)
    if tensor_shape is not None and tensor_shape != tuple(est.input_shape_):
        raise ValueError(
            f"X has samples of shape {tensor_shape}, but {type(est).__name__} was "
            f"fitted on samples of shape {tuple(est.input_shape_)}"
        )
    # sklearn's finiteness check would raise a plain ValueError without the index
    X2 = validate_data(
        est,
        X,
        reset=False,
        dtype=np.float64,
        ensure_min_samples=0,
        ensure_all_finite=False,
    )
    check_finite_input(X2, caller_shape if caller_shape is not None else X2.shape)
    return X2, None


def warn_not_converged(name: str, max_iter: int, steps: str, tol: float) -> None:
    """The ConvergenceWarning of a fit that used all ``max_iter`` ``steps``,
    pointing at the caller of ``fit`` (past the :func:`single_blas_thread`
    wrapper)."""
    warnings.warn(
        f"{name} did not converge in max_iter={max_iter} {steps} "
        f"(tol={tol}); increase max_iter or tol.",
        ConvergenceWarning,
        stacklevel=4,
    )


def check_file_caps(
    name: str,
    kind: str,
    shape: Sequence[int],
    n_experts: int,
    n_outputs: int,
    gate_rank: int | None,
    expert_ranks: Sequence[int],
    settings: str,
) -> None:
    """Refuse, before any work, a fit whose model would break a cap of the model
    file (docs/format.md, "Caps"): a rank, a number of experts, classes or outputs,
    an input order, or a size. The check is the Rust reader's own
    (``tme._core.check_model_size``), so the estimators and the reader cannot
    disagree. Without the compiled module (training only) nothing is checked
    here; the writer still refuses such a model when it is saved. ``settings``
    names the estimator's parameters behind the sizes, for the message.
    """
    try:
        from ._core import check_model_size
    except ImportError:  # pragma: no cover - a source tree without the extension
        return
    from .exceptions import ModelFormatError

    try:
        check_model_size(
            kind,
            [int(d) for d in shape],
            int(n_experts),
            int(n_outputs),
            None if gate_rank is None else int(gate_rank),
            [int(r) for r in expert_ranks],
        )
    except ModelFormatError as exc:
        detail = str(exc).removeprefix("invalid model file: ")
        raise ValueError(
            f"{name}.fit with {settings}: {detail}, the cap of the model file "
            "format; a model of these sizes could not be saved or loaded (input "
            f"shape {list(shape)}, {n_experts} expert(s) or class(es), {n_outputs} "
            "output(s))"
        ) from None


def check_has_samples(what: str, shape: Sequence[int]) -> None:
    """Raise ValueError when ``shape`` (of X) has no samples.

    Parameters
    ----------
    what : the operation that needs them, e.g. ``"TensorRidge.fit"``
    shape : the shape of X as the caller passed it
    """
    if shape[0] == 0:
        raise ValueError(
            f"{what} needs at least 1 sample; found 0 samples "
            f"(X of shape {tuple(shape)})"
        )


def check_finite_input(
    X2: NDArray[np.float64], shape: Sequence[int], argument: str = "X"
) -> None:
    """Raise :class:`tme.InputError` at the first NaN or infinite value of ``X2``.

    The message is the one of :class:`tme.Predictor`: the value and its index in
    the caller's array of shape ``shape`` (which ``X2`` flattens in C order).
    """
    with overflow_checked():  # finite values may sum to infinity: checked below
        total = np.sum(X2)
    if np.isfinite(total):  # one pass when all is well, as sklearn does
        return
    bad = np.flatnonzero(~np.isfinite(X2.ravel()))
    if bad.size == 0:  # the sum overflowed, not a value
        return
    flat = int(bad[0])
    value = float(X2.ravel()[flat])
    text = "NaN" if np.isnan(value) else ("inf" if value > 0 else "-inf")
    at = ", ".join(str(int(i)) for i in np.unravel_index(flat, tuple(shape)))
    raise InputError(
        f"`{argument}`: expected finite values, found {text} at {argument}[{at}] "
        f"(flat index {flat})"
    )


def finite_array(argument: str, value: Any) -> NDArray[np.float64]:
    """``value`` as a float64 array: ValueError when it is not numbers,
    :class:`tme.InputError` at its first NaN or infinite value."""
    try:
        x = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"`{argument}`: expected numbers, found {exc}") from None
    check_finite_input(x.reshape(-1), x.shape, argument)
    return x


def overflow_checked() -> np.errstate:
    """A context in which numpy does not warn about overflow and invalid operations.

    For computations whose result is then checked (:func:`check_finite_result`,
    :func:`check_finite_parameters`): the check raises a clear error, which a
    RuntimeWarning first would only obscure.
    """
    return np.errstate(over="ignore", invalid="ignore")


def check_finite_result(
    method: str, result: NDArray[np.float64], arguments: str = "`X`"
) -> NDArray[np.float64]:
    """Return ``result``, or raise :class:`tme.InputError` if a value is not finite.

    Called on every prediction of finite inputs: a non-finite value there means
    an intermediate result left the float64 range, which :class:`tme.Predictor`
    reports with the same error, so that Python never returns a silent NaN or
    infinity.

    Parameters
    ----------
    method : the public method, named in the message
    result : its result, one row (first axis) per sample, or a 0-d value
    arguments : the inputs, as named in the message
    """
    finite = np.isfinite(result)
    if finite.all():
        return result
    which = "the values are"
    if result.ndim >= 1:
        rows = np.flatnonzero(~finite.reshape(result.shape[0], -1).all(axis=1))
        which = f"the values of sample {int(rows[0])} are"
    # tme.Predictor's words, then which sample and what went wrong
    raise InputError(
        f"{method}: an intermediate result overflowed although every value of "
        f"{arguments} was finite ({which} too large for this model: the result "
        "is not finite)"
    )


def scale_exponent(A: NDArray[np.float64]) -> int:
    """The power of two by which a fit divides ``A``: 0 for data of a safe magnitude.

    Returns ``e`` such that ``max |A| / 2**e`` lies in [1, 2) when ``max |A|`` is
    above ``2**SAFE_EXPONENT`` (see :data:`SAFE_EXPONENT`), else 0. Scaling by a
    power of two is exact, so the fit on ``A / 2**e`` is the same arithmetic
    whatever the original magnitude.

    Small data are not scaled up: the penalties, in the caller's units, then
    outweigh the data term, and the fit is the strongly penalised one it should
    be; scaling up would only make the rescaled penalty overflow.
    """
    top = float(np.max(np.abs(A), initial=0.0))
    if top <= 2.0**SAFE_EXPONENT:
        return 0
    return int(np.frexp(top)[1]) - 1


def rescaled_penalty(
    alpha: float, weight_exponent: float, n_modes: int, loss_exponent: int
) -> float:
    """The penalty of a fit on rescaled data, equivalent to ``alpha`` on the caller's.

    When the data are divided by powers of two, the weight tensors in the caller's
    units are ``2**weight_exponent`` times those fitted, each of the ``n_modes``
    factors ``2**(weight_exponent / n_modes)`` times; the data term of the
    objective is ``2**loss_exponent`` times the fitted one (0 for a
    log-likelihood, twice the output exponent for squared errors). Dividing the
    caller's objective by that gives the fitted penalty
    ``alpha * 2**(2 * weight_exponent / n_modes - loss_exponent)``.

    Only ever called with data divided, never multiplied (see
    :func:`scale_exponent`): the exponent is then at most 0 and the penalty
    cannot overflow.
    """
    log2 = 2.0 * weight_exponent / n_modes - loss_exponent
    if log2 == int(log2):
        return float(np.ldexp(alpha, int(log2)))  # exact
    return float(alpha * np.exp2(log2))


def check_finite_parameters(
    what: str, limit: str, **params: ArrayLike | Sequence[NDArray]
) -> None:
    """Raise ValueError when a fitted parameter, mapped back to the caller's units,
    left the float64 range.

    Parameters
    ----------
    what : the estimator
    limit : why the values are too large, with the magnitudes found and the limit
    params : the parameters (arrays, or lists of arrays such as CP factors), by
        attribute name
    """

    def finite(value: Any) -> bool:
        if isinstance(value, list | tuple):  # CP factors: arrays of several shapes
            return all(finite(v) for v in value)
        return bool(np.all(np.isfinite(value)))

    bad = [name for name, value in params.items() if not finite(value)]
    if bad:
        raise ValueError(
            f"{what}: the fitted {', '.join(bad)} overflow float64 ({limit}); "
            "rescale the data"
        )


def check_init_labels(
    init_labels: Any, n: int, k: int | None, init: str
) -> NDArray | None:
    """``init_labels`` of a mixture fit as n integers in [0, k) (None when not
    given); a ValueError that says what was expected otherwise. ``k`` is None when
    the number of experts is to be chosen, which labels would fix."""
    if init_labels is None:
        if init == "labels":
            raise ValueError('init="labels" needs init_labels; found None')
        return None
    if k is None:
        raise ValueError(
            "n_experts='auto' chooses the number of experts, and init_labels "
            "fix it; pass n_experts=max(init_labels) + 1 or no init_labels"
        )
    labels = np.asarray(init_labels)
    if labels.shape != (n,) or not np.issubdtype(labels.dtype, np.integer):
        raise ValueError(
            f"init_labels must be {n} integers (one expert per sample); "
            f"found shape {labels.shape} and dtype {labels.dtype}"
        )
    if labels.min() < 0 or labels.max() >= k:
        raise ValueError(
            f"init_labels must lie in [0, {k}); found values in "
            f"[{labels.min()}, {labels.max()}]"
        )
    return labels


def check_groups(groups: Any, n: int) -> NDArray | None:
    """``groups`` of a mixture fit (the group of each training sample, e.g. its
    repetition) as an (n,) array of group indices 0 .. G - 1 (None when not
    given); a ValueError that says what was expected otherwise."""
    if groups is None:
        return None
    values = np.asarray(groups)
    if values.shape != (n,):
        raise ValueError(
            f"groups must hold one group per sample, shape ({n},); "
            f"found shape {values.shape}"
        )
    if values.dtype.kind not in "biuUSO" and not np.issubdtype(
        values.dtype, np.floating
    ):
        raise ValueError(
            f"groups must be numbers or strings; found dtype {values.dtype}"
        )
    if np.issubdtype(values.dtype, np.floating) and not np.all(np.isfinite(values)):
        raise ValueError("groups must be finite; found NaN or Inf")
    if values.dtype.kind == "O" and any(_is_missing(v) for v in values):
        # e.g. a pandas column with a gap: NaN != NaN would split one label in two
        raise ValueError("groups must be finite; found NaN, Inf or None")
    try:
        _, index = np.unique(values, return_inverse=True)
    except TypeError as err:
        raise ValueError(f"groups must be sortable labels; {err}") from None
    return index.reshape(n)


def _is_missing(value: Any) -> bool:
    """None, or a real number that is not finite (an element of object groups)."""
    if value is None:
        return True
    return isinstance(value, numbers.Real) and not np.isfinite(float(value))
