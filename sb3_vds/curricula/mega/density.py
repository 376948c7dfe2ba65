"""A Gaussian kernel density estimate over goals, on per-dimension z-scored coordinates (MEGA and OMEGA).

MEGA (Pitis et al. 2020, Section 4) models the density of achieved goals with a Gaussian KDE of bandwidth 0.1
on goals whose every dimension is z-scored with the mean and standard deviation of the fitted sample, and
OMEGA (Section 5) fits a second one on the env's own desired goals, normalised with the first one's
statistics so that the two log-densities are comparable. :class:`GaussianKDE` is that estimate, evaluated
for a whole batch of queries (every candidate of every starting env) in one pass.
"""

from __future__ import annotations

import math

import numpy as np
import torch as th

from sb3_vds.common._validation import check_float

#: Added to each dimension's standard deviation, so that a dimension the sample holds constant (a goal
#: coordinate no episode moved yet) does not divide by zero.
STD_EPSILON = 1e-4
#: Kernel-by-query entries per pass (1 MiB of float32): a pass that stays in a core's cache. With two training
#: runs on two cores, OMEGA's alpha fit (1,000 queries x 10,000 kernels) took a median 24 ms against 52 ms in
#: passes of 4M entries, and a goal choice's density 2.8 ms against 7.5 ms. The matrix product's blocking may
#: depend on a pass's rows, so values can differ in float32's last digits (1e-4 for 15-D goals); for 2- and 3-D
#: goals against 10,000 kernels they came out bit-identical to the 4M passes.
_CHUNK_ENTRIES = 262_144
#: exp() arguments (after subtracting each query's largest) are clamped here: their terms are below e^-80 of the
#: largest one, and exp() slows down severalfold on the underflowing (denormal) values they would give.
_MIN_EXPONENT = -80.0


class GaussianKDE:
    """Gaussian kernel density estimate: ``log p(q) = log mean_j N(z(q); z(x_j), h^2 I)``, ``z`` the z-scoring.

    The density is that of the z-scored space (the Jacobian of the z-scoring is left out): it ranks queries
    and compares two estimates normalised with the same statistics, which is all MEGA and OMEGA ask of it.

    :param bandwidth: h, the kernel's standard deviation in z-scored units (MEGA: 0.1)
    :param dtype: the precision of the kernel sums. float32 (default) halves the cost of a goal choice, where the
        density is most of it, for an error of about 1e-4 in a log-density (1e-3 at 5 standard deviations
        from the samples' mean): nothing next to the differences MEGA ranks; float64 is exact to ~1e-12
    """

    def __init__(self, bandwidth: float = 0.1, dtype: th.dtype = th.float32) -> None:
        self.bandwidth = check_float("GaussianKDE", "bandwidth", bandwidth, 0.1, low=0.0, low_open=True)
        if dtype not in (th.float32, th.float64):
            raise ValueError(f"GaussianKDE: dtype must be torch.float32 or torch.float64, got {dtype}.")
        self.dtype = dtype
        self.mean: np.ndarray | None = None
        self.std: np.ndarray | None = None
        self._points: th.Tensor | None = None
        self._squared_norms: th.Tensor | None = None

    @property
    def fitted(self) -> bool:
        """Whether :meth:`fit` has been called."""
        return self._points is not None

    @property
    def n_samples(self) -> int:
        """Kernels in the estimate (0 before :meth:`fit`)."""
        return 0 if self._points is None else int(self._points.shape[0])

    def fit(self, samples: np.ndarray, mean: np.ndarray | None = None, std: np.ndarray | None = None) -> GaussianKDE:
        """Place one kernel on each sample.

        :param samples: goals ``(m, goal_dim)`` (or ``(m, ...)``, flattened per goal)
        :param mean: the z-scoring's mean per dimension; None: the samples' (OMEGA passes the achieved goals')
        :param std: the z-scoring's standard deviation per dimension, :data:`STD_EPSILON` included; None: the
            samples' plus :data:`STD_EPSILON`
        :return: self
        """
        points = np.asarray(samples, dtype=np.float64)
        points = points.reshape(len(points), -1)
        if len(points) == 0 or not np.all(np.isfinite(points)):
            raise ValueError(
                f"GaussianKDE.fit needs at least one finite sample, got {len(points)} samples"
                f"{'' if len(points) == 0 else ' with NaN/inf values'}: fit it on goals the buffer holds."
            )
        if (mean is None) != (std is None):
            raise ValueError("GaussianKDE.fit: pass both mean and std (another estimate's statistics), or neither.")
        self.mean = points.mean(axis=0) if mean is None else np.asarray(mean, dtype=np.float64).reshape(-1)
        self.std = points.std(axis=0) + STD_EPSILON if std is None else np.asarray(std, dtype=np.float64).reshape(-1)
        if self.mean.shape != (points.shape[1],) or self.std.shape != (points.shape[1],):
            raise ValueError(
                f"GaussianKDE.fit: mean and std must have one entry per goal dimension ({points.shape[1]}), got "
                f"{self.mean.shape} and {self.std.shape}."
            )
        self._points = th.as_tensor(self.normalize(points), dtype=self.dtype)
        self._squared_norms = self._points.square().sum(dim=1)
        return self

    def normalize(self, goals: np.ndarray) -> np.ndarray:
        """Z-score goals with the estimate's statistics.

        :param goals: goals ``(..., goal_dim)``
        :return: ``(goals - mean) / std``, same shape
        """
        if self.mean is None or self.std is None:
            raise RuntimeError("GaussianKDE: call fit(samples) before using the estimate.")
        goals = np.asarray(goals, dtype=np.float64)
        return (goals - self.mean) / self.std

    def log_density(self, queries: np.ndarray) -> np.ndarray:
        """log p of every query, in batches over queries and kernels (no Python loop over queries).

        :param queries: goals ``(..., goal_dim)``, e.g. ``(n_envs, n_candidates, goal_dim)``
        :return: log-densities ``queries.shape[:-1]``
        """
        if self._points is None or self._squared_norms is None:
            raise RuntimeError("GaussianKDE: call fit(samples) before log_density(queries).")
        queries = np.asarray(queries, dtype=np.float64)
        goal_dim = self._points.shape[1]
        if queries.shape[-1] != goal_dim:
            raise ValueError(f"GaussianKDE.log_density: queries must end in goal_dim={goal_dim}, got {queries.shape}.")
        batch_shape = queries.shape[:-1]
        normalized = self.normalize(queries).reshape(-1, goal_dim)
        flat = th.as_tensor(normalized, dtype=self.dtype)
        scale = -0.5 / self.bandwidth**2
        # log N(z; x_j, h^2 I) = scale * |z - x_j|^2 - d/2 log(2 pi h^2); the mean over kernels adds -log m.
        constant = -math.log(self.n_samples) - 0.5 * goal_dim * math.log(2.0 * math.pi * self.bandwidth**2)
        rows = max(1, _CHUNK_ENTRIES // self.n_samples)
        results = []
        for start in range(0, len(flat), rows):
            chunk = flat[start : start + rows]
            # scale * (|x|^2 - 2 z.x) as one matrix product for the whole chunk; scale * |z|^2, the same for every
            # kernel of a query, is added after the log-sum-exp (in float64), saving a pass over the matrix.
            exponents = th.addmm(self._squared_norms * scale, chunk, self._points.T, alpha=-2.0 * scale)
            peak = exponents.amax(dim=1, keepdim=True)
            exponents.sub_(peak).clamp_(min=_MIN_EXPONENT).exp_()
            results.append(peak[:, 0].double() + exponents.sum(dim=1).double().log())
        values = th.cat(results).numpy() if results else np.zeros(0)
        values = values + scale * np.square(normalized).sum(axis=1)
        return values.reshape(batch_shape) + constant


#: OMEGA's b in alpha = 1 / max(b + mean log p_dg(dg) - mean log p_ag(dg), 1).
OMEGA_BIAS = -3.0


def omega_alpha(achieved: GaussianKDE, desired_goals: np.ndarray, bias: float = OMEGA_BIAS) -> float:
    """OMEGA's alpha = 1 / max(b + mean log p_dg(dg) - mean log p_ag(dg), 1) over the desired goals ``dg``.

    p_dg is a KDE of ``desired_goals`` with the achieved-goal estimate's bandwidth and z-scoring statistics,
    so that both log-densities are in the same coordinates.

    :param achieved: the achieved goals' density estimate (fitted)
    :param desired_goals: the env's own desired goals ``(m, goal_dim)`` (OMEGA: 1,000 of them)
    :param bias: b (OMEGA: -3)
    :return: alpha in (0, 1]
    """
    desired = GaussianKDE(achieved.bandwidth).fit(desired_goals, mean=achieved.mean, std=achieved.std)
    goals = np.asarray(desired_goals, dtype=np.float64).reshape(len(desired_goals), -1)
    gap = bias + float(np.mean(desired.log_density(goals))) - float(np.mean(achieved.log_density(goals)))
    return 1.0 / max(gap, 1.0)
