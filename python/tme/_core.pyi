"""Type stubs of the compiled module ``tme._core`` (Rust core, pyo3 bindings).

Users reach :class:`Predictor` as ``tme.Predictor`` or through
``estimator.to_predictor()``.
"""

import os
from typing import Literal, final

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Predictor", "__version__", "version"]

__version__: str

def version() -> str:
    """Version of the compiled core (equals the Python package version).

    Examples
    --------
    >>> from tme import _core
    >>> _core.version() == _core.__version__
    True
    """

@final
class Predictor:
    """A tme, trr or tlr model file loaded into the Rust core, ready to predict.

    The file is validated and its CP factors are folded into one dense weight
    matrix at load time, so a sample costs one matrix-vector product, a softmax
    and a weighted sum, whatever the ranks.

    Create one with :meth:`load`, :meth:`from_bytes` or an estimator's
    ``to_predictor()``; there is no public constructor.

    Input arrays (``X``) of every method but :meth:`predict_one` may be any
    array-like of real numbers (float or integer dtype), of shape
    ``(n, *input_shape)``, ``(n, P)`` for a batch, or ``input_shape``, ``(P,)``
    for one sample (the result then has no batch axis; an array of exactly
    ``input_shape`` is always one sample). A float64, C-contiguous ndarray is
    read in place; anything else (float32, integers, lists, Fortran order,
    strided views) is converted once with
    ``numpy.require(X, numpy.float64, "CA")`` (C order, aligned). Complex, boolean,
    object and string dtypes raise :class:`tme.InputError`.

    Thread safety: a Predictor is immutable apart from a small workspace behind
    a mutex, so one instance can be shared by many threads. Calls on a batch
    whose work reaches about 2**18 multiply-adds (about 20 µs) release the GIL;
    shorter calls, and :meth:`predict_one` always, keep it, since handing the
    GIL back to a busy interpreter can cost far more than the call itself.

    Errors: :class:`tme.InputError` (a ``ValueError``) for a wrong shape,
    dtype, layout or a NaN/infinite value (the message says what was expected
    and what was found, and where the bad value is);
    :class:`tme.ModelFormatError` (a ``ValueError``) for a malformed model file;
    :class:`tme.ModelFileNotFoundError` (a ``FileNotFoundError``) for a missing
    path, ``OSError`` for other I/O failures;
    :class:`tme.UnsupportedOperationError` (a ``TmeError`` and a ``TypeError``,
    not a ``ValueError``: the arguments are fine, the model kind is wrong) for an
    operation the model kind does not have (:meth:`predict_proba` of a
    regression, :meth:`predict_covariance` of a classifier).

    Examples
    --------
    >>> import numpy as np, tme
    >>> rng = np.random.default_rng(0)
    >>> X, y = rng.normal(size=(80, 3, 4)), rng.normal(size=(80, 2))
    >>> est = tme.TensorRidge(rank=1).fit(X, y)
    >>> predictor = est.to_predictor()
    >>> predictor
    Predictor(kind='trr', input_shape=(3, 4), n_experts=1, n_outputs=2)
    >>> bool(np.allclose(predictor.predict(X), est.predict(X), rtol=1e-12))
    True
    >>> predictor.predict(X[0]).shape
    (2,)
    """

    @staticmethod
    def load(path: str | os.PathLike[str]) -> Predictor:
        """Load a model file (format v1) from disk.

        Parameters
        ----------
        path : str or path-like

        Returns
        -------
        Predictor

        Raises
        ------
        tme.ModelFileNotFoundError
            If the path does not exist (also a ``FileNotFoundError``).
        OSError
            If the file cannot be read otherwise (e.g. ``PermissionError``).
        tme.ModelFormatError
            If the file is not a valid model file; the message names the
            tensor or metadata key, the expected and the found value.

        Examples
        --------
        >>> import os, tempfile, numpy as np, tme
        >>> X, y = np.random.default_rng(0).normal(size=(50, 6)), np.arange(50.0)
        >>> path = os.path.join(tempfile.mkdtemp(), "model.tme")
        >>> _ = tme.TensorRidge().fit(X, y).save(path)
        >>> tme.Predictor.load(path).kind
        'trr'
        """

    @staticmethod
    def from_bytes(data: bytes) -> Predictor:
        """Load a model file (format v1) from its bytes.

        Parameters
        ----------
        data : bytes
            The whole file, e.g. ``estimator.to_bytes()``.

        Returns
        -------
        Predictor

        Raises
        ------
        tme.ModelFormatError
            If the bytes are not a valid model file.

        Examples
        --------
        >>> import numpy as np, tme
        >>> X, y = np.random.default_rng(0).normal(size=(50, 6)), np.arange(50.0)
        >>> p = tme.Predictor.from_bytes(tme.TensorRidge().fit(X, y).to_bytes())
        >>> (p.n_inputs, p.n_outputs)
        (6, 1)
        """

    def predict(self, X: ArrayLike) -> NDArray[np.float64]:
        """Predict a batch, or one sample.

        For tme, the gated mean ``sum_k g_k(X) mu_k(X)``; for trr, the ridge
        prediction; for tlr, the class probabilities.

        Parameters
        ----------
        X : array_like of shape (n, *input_shape), (n, P), input_shape or (P,)

        Returns
        -------
        ndarray of shape (n, prediction_len) or (prediction_len,)
            ``prediction_len`` is ``n_outputs`` (tme, trr) or ``n_experts``
            (tlr). A model fitted on a 1-D target still gives
            ``(n, 1)`` here (the estimator's ``predict`` gives ``(n,)``).

        Raises
        ------
        tme.InputError
            For a shape that fits none of the forms, a non-real dtype, or a
            NaN/infinite value (reported as e.g. ``X[2, 0, 1]``).

        Examples
        --------
        >>> import numpy as np, tme
        >>> rng = np.random.default_rng(0)
        >>> X, y = rng.normal(size=(40, 2, 3)), rng.normal(size=(40, 2))
        >>> p = tme.TensorRidge().fit(X, y).to_predictor()
        >>> p.predict(X).shape, p.predict(X.reshape(40, 6)).shape, p.predict(X[0]).shape
        ((40, 2), (40, 2), (2,))
        """

    def predict_one(
        self, x: NDArray[np.float64], out: NDArray[np.float64] | None = None
    ) -> NDArray[np.float64]:
        """Predict one sample: the fast path for control loops.

        Nothing is converted on this path: ``x`` must already be a float64,
        C-contiguous ndarray. With ``out`` given, the prediction is written
        into it and ``out`` itself is returned, and the call allocates nothing.

        Parameters
        ----------
        x : ndarray of float64, shape input_shape or (P,), C-contiguous
        out : ndarray of float64, shape (prediction_len,), optional
            Writeable and C-contiguous, not sharing memory with ``x``.

        Returns
        -------
        ndarray of shape (prediction_len,)
            ``out`` when given, else a new array.

        Raises
        ------
        tme.InputError
            If ``x`` is not a float64 C-contiguous ndarray of one sample's
            shape (the message says what to pass instead), if ``out`` has the
            wrong shape, dtype or layout, is read-only or overlaps ``x``, or if
            ``x`` holds a NaN or an infinity (``out`` is then left untouched).

        Examples
        --------
        >>> import numpy as np, tme
        >>> rng = np.random.default_rng(0)
        >>> X, y = rng.normal(size=(40, 2, 3)), rng.normal(size=(40, 2))
        >>> p = tme.TensorRidge().fit(X, y).to_predictor()
        >>> buf = np.empty(p.prediction_len)
        >>> x = np.ascontiguousarray(X[0])
        >>> p.predict_one(x, out=buf) is buf
        True
        >>> bool(np.allclose(buf, p.predict(x)))
        True
        """

    def gate_probabilities(self, X: ArrayLike) -> NDArray[np.float64]:
        """Gate probabilities ``g_k(X)``.

        For tme the gate over the experts, for tlr the class probabilities,
        for trr (one expert, no gate) ones.

        Parameters
        ----------
        X : array_like of shape (n, *input_shape), (n, P), input_shape or (P,)

        Returns
        -------
        ndarray of shape (n, n_experts) or (n_experts,)

        Examples
        --------
        >>> import numpy as np, tme
        >>> rng = np.random.default_rng(0)
        >>> X = rng.normal(size=(60, 4))
        >>> y, labels = rng.normal(size=60), (X[:, 0] > 0).astype(int)
        >>> est = tme.TensorMixtureOfExperts(n_experts=2, random_state=0)
        >>> p = est.fit(X, y, init_labels=labels).to_predictor()
        >>> g = p.gate_probabilities(X)
        >>> g.shape, bool(np.allclose(g.sum(axis=1), 1.0))
        ((60, 2), True)
        """

    def predict_covariance(self, X: ArrayLike) -> NDArray[np.float64]:
        """Predictive covariance ``sum_k g_k (Sigma_k + mu_k mu_k^T) - y y^T``.

        Available for tme models, and for trr models whose file has a noise
        covariance (see :attr:`has_predictive_covariance`).

        Parameters
        ----------
        X : array_like of shape (n, *input_shape), (n, P), input_shape or (P,)

        Returns
        -------
        ndarray of shape (n, n_outputs, n_outputs) or (n_outputs, n_outputs)

        Raises
        ------
        tme.UnsupportedOperationError
            For a tlr model, or a trr model without covariance.

        Examples
        --------
        >>> import numpy as np, tme
        >>> rng = np.random.default_rng(0)
        >>> X = rng.normal(size=(60, 4))
        >>> y, labels = rng.normal(size=(60, 2)), (X[:, 0] > 0).astype(int)
        >>> est = tme.TensorMixtureOfExperts(n_experts=2, random_state=0)
        >>> p = est.fit(X, y, init_labels=labels).to_predictor()
        >>> p.predict_covariance(X).shape, p.predict_covariance(X[0]).shape
        ((60, 2, 2), (2, 2))
        """

    def predict_proba(self, X: ArrayLike) -> NDArray[np.float64]:
        """Class probabilities of a tlr model (classifier).

        Parameters
        ----------
        X : array_like of shape (n, *input_shape), (n, P), input_shape or (P,)

        Returns
        -------
        ndarray of shape (n, n_experts) or (n_experts,)
            One column per class, in the order of the estimator's ``classes_``.

        Raises
        ------
        tme.UnsupportedOperationError
            For a tme or trr model (use :meth:`predict` or
            :meth:`gate_probabilities`).

        Examples
        --------
        >>> import numpy as np, tme
        >>> rng = np.random.default_rng(0)
        >>> X = rng.normal(size=(60, 2, 3))
        >>> labels = (X[:, 0, 0] > 0).astype(int)
        >>> p = tme.TensorLogisticRegression().fit(X, labels).to_predictor()
        >>> proba = p.predict_proba(X)
        >>> proba.shape, bool(np.allclose(proba.sum(axis=1), 1.0))
        ((60, 2), True)
        """

    @property
    def input_shape(self) -> tuple[int, ...]:
        """The shape of one input sample, e.g. ``(8, 40)``."""

    @property
    def n_inputs(self) -> int:
        """P, the number of values in one sample (product of ``input_shape``)."""

    @property
    def n_outputs(self) -> int:
        """D_out, the number of regression outputs (0 for tlr)."""

    @property
    def n_experts(self) -> int:
        """K: the number of experts (tme), 1 (trr), or of classes (tlr)."""

    @property
    def prediction_len(self) -> int:
        """Length of one prediction: ``n_outputs``, or ``n_experts`` for tlr.

        The length of the ``out`` buffer of :meth:`predict_one`.
        """

    @property
    def has_predictive_covariance(self) -> bool:
        """Whether :meth:`predict_covariance` works for this model."""

    @property
    def kind(self) -> Literal["tme", "trr", "tlr"]:
        """The kind of model: ``"tme"``, ``"trr"`` or ``"tlr"``."""
