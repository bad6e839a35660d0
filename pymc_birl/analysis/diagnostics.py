"""Diagnostics helpers for BIRL posteriors: per-trajectory log-likelihood for LOO."""

from __future__ import annotations

import arviz as az
import numpy as np
import xarray as xr
from numpy.typing import ArrayLike

__all__ = ["trajectory_log_likelihood"]


def trajectory_log_likelihood(
    idata: az.InferenceData, *, var_name: str = "actions", trajectory: ArrayLike | None = None
) -> az.InferenceData:
    """Sum the pointwise log-likelihood over the steps of each trajectory.

    ``az.loo`` on the result is leave-one-*trajectory*-out LOO, which respects the
    dependence between the steps of one demonstration; ``az.loo`` on the original is
    leave-one-step-out.

    Parameters
    ----------
    idata : InferenceData
        With a ``log_likelihood`` group (``idata_kwargs={"log_likelihood": True}``).
    var_name : str
        The observed variable (``"actions"`` in :func:`pymc_birl.build_birl_model`).
    trajectory : array_like of int (N,), optional
        The trajectory id of each step; by default ``constant_data["trajectory"]``.

    Returns
    -------
    InferenceData
        A copy whose ``log_likelihood[var_name]`` has dims ``(chain, draw, trajectory)``.
    """
    if "log_likelihood" not in idata.groups():
        raise ValueError(
            "idata has no log_likelihood group: sample with "
            "idata_kwargs={'log_likelihood': True} or call pm.compute_log_likelihood"
        )
    ll = idata.log_likelihood[var_name]
    step_dim = [d for d in ll.dims if d not in ("chain", "draw")]
    if len(step_dim) != 1:
        raise ValueError(f"log_likelihood[{var_name!r}] must have one step dim, got {ll.dims}")
    if trajectory is None:
        if "constant_data" not in idata.groups() or "trajectory" not in idata.constant_data:
            raise ValueError("pass trajectory=..., idata has no constant_data['trajectory']")
        trajectory = idata.constant_data["trajectory"].values
    trajectory = np.asarray(trajectory)
    if trajectory.shape != (ll.sizes[step_dim[0]],):
        raise ValueError(
            f"trajectory must have one id per step ({ll.sizes[step_dim[0]]}), "
            f"got {trajectory.shape}"
        )
    grouped = ll.assign_coords({step_dim[0]: trajectory}).groupby(step_dim[0]).sum()
    grouped = grouped.rename({step_dim[0]: "trajectory"})
    out = idata.copy()
    out.log_likelihood = xr.Dataset({var_name: grouped})
    return out
