"""``BIRL``: a convenience estimator on top of :func:`pymc_birl.build_birl_model`."""

from __future__ import annotations

import inspect
import json
import logging
from pathlib import Path
from typing import Any

import arviz as az
import numpy as np
import pymc as pm
import xarray as xr

from pymc_birl.inference.sampling import (
    FIT_METHOD_ATTR,
    FIT_METHODS,
    FitMethod,
    RandomSeed,
    fit,
)
from pymc_birl.mdp import TabularMDP
from pymc_birl.mdp.demonstrations import Demonstrations
from pymc_birl.model.build import build_birl_model

__all__ = ["BIRL", "FIT_METHODS"]

_log = logging.getLogger("pymc_birl")

_MODEL_OPTIONS = tuple(
    name
    for name, p in inspect.signature(build_birl_model).parameters.items()
    if p.kind is inspect.Parameter.KEYWORD_ONLY
)
_CONFIG_GROUP = "birl_config"


class BIRL:
    """Fit, summarise, act on and save a BIRL posterior in a few lines.

    Parameters
    ----------
    mdp : TabularMDP
    demonstrations : Demonstrations
    **model_options
        Options of :func:`pymc_birl.build_birl_model` (``reward_kind``, ``prior``,
        ``prior_scale``, ``beta``, ``bellman``, ``identification``, ``reference_state``,
        ``deterministics``, ``parametrization``). Unknown names raise with the valid list.

    Examples
    --------
    >>> import numpy as np
    >>> from pymc_birl import BIRL, envs, simulate_demonstrations
    >>> mdp = envs.gridworld(3, 3)
    >>> reward = np.zeros(9); reward[8] = 1.0
    >>> demos = simulate_demonstrations(mdp, reward, beta=5.0, n_trajectories=5, horizon=5,
    ...                                 rng=0)
    >>> birl = BIRL(mdp, demos, beta=5.0)
    >>> idata = birl.fit(method="map", progressbar=False)
    >>> int(np.argmax(idata.posterior["reward"].values[0, 0]))
    8
    """

    def __init__(self, mdp: TabularMDP, demonstrations: Demonstrations, **model_options: Any):
        unknown = sorted(set(model_options) - set(_MODEL_OPTIONS))
        if unknown:
            raise TypeError(
                f"unknown model option(s) {unknown}; valid options are {list(_MODEL_OPTIONS)}"
            )
        self.mdp = mdp
        self.demonstrations = demonstrations
        self.model_options = dict(model_options)
        self.model = build_birl_model(mdp, demonstrations, **model_options)
        self.idata: az.InferenceData | None = None
        self.fit_method: str | None = None

    # ------------------------------------------------------------------ fitting
    def fit(
        self,
        method: FitMethod = "auto",
        *,
        random_seed: RandomSeed = None,
        progressbar: bool = True,
        **sampler_options: Any,
    ) -> az.InferenceData:
        """Approximate the posterior and return InferenceData with ``log_likelihood``.

        Runs :func:`pymc_birl.inference.fit` on :attr:`model`, so
        ``fit(build_birl_model(mdp, demos, **options), method=..., ...)`` gives the same
        draws for the same seed; the estimator adds two things: PolicyWalk's box defaults
        to ``r_max = 3 * prior_scale``, and the result always has an ``observed_data``
        group (ADVI and MAP have none of their own).

        Parameters
        ----------
        method : {"auto", "nuts", "nutpie", "numpyro", "blackjax", "metropolis", \
"policywalk", "advi", "map"}
            See :func:`pymc_birl.inference.fit` for each method and its defaults.
            ``"auto"`` (default) resolves to the NUTS of
            :func:`pymc_birl.inference.default_sampler`; the method run is stored in
            ``idata.posterior.attrs["birl_fit_method"]`` and in :attr:`fit_method`.
        random_seed : int, sequence of int or numpy Generator, optional
        progressbar : bool
        **sampler_options
            Options of :func:`pymc_birl.inference.fit`, passed on to ``pm.sample`` /
            ``pm.fit`` / ``pm.find_MAP``.

        Returns
        -------
        arviz.InferenceData
            Also stored as :attr:`idata`.
        """
        opts = dict(sampler_options)
        if method == "policywalk" and "step" not in opts:
            # PolicyWalk's grid box in units of the prior: three prior standard deviations
            opts.setdefault("r_max", 3.0 * float(self.model_options.get("prior_scale", 1.0)))
        idata = fit(
            self.model, method=method, random_seed=random_seed, progressbar=progressbar, **opts
        )
        if "observed_data" not in idata.groups():
            idata.add_groups(
                observed_data=xr.Dataset(
                    {"actions": ("step", np.asarray(self.demonstrations.actions))},
                    coords={"step": np.arange(self.demonstrations.n_steps)},
                )
            )
        self.idata = idata
        self.fit_method = idata.posterior.attrs[FIT_METHOD_ATTR]
        return idata

    def _require_fit(self) -> az.InferenceData:
        if self.idata is None:
            raise RuntimeError("call fit() first")
        return self.idata

    # ------------------------------------------------------------------ using the fit
    def sample_posterior_predictive(self, *, random_seed: RandomSeed = None, **kwargs: Any):
        """Simulated expert actions at the demonstrated states, added to ``self.idata``."""
        idata = self._require_fit()
        with self.model:
            # var_names given explicitly: without it PyMC 5.28 appends the observed variable
            # to the model a second time and later sampling of this model fails.
            pm.sample_posterior_predictive(
                idata,
                var_names=["actions"],
                extend_inferencedata=True,
                random_seed=random_seed,
                progressbar=kwargs.pop("progressbar", False),
                **kwargs,
            )
        return idata

    def summary(self, **kwargs: Any):
        """``az.summary`` of the reward (and ``beta`` when it is inferred)."""
        idata = self._require_fit()
        var_names = kwargs.pop("var_names", [v for v in ("reward", "beta") if v in idata.posterior])
        return az.summary(idata, var_names=var_names, **kwargs)

    def policy(self, kind: str = "mean", **kwargs: Any):
        """A policy from the posterior: ``"mean"``, ``"bayes"`` or ``"cvar"``.

        See :func:`pymc_birl.analysis.policy.mean_reward_policy`,
        :func:`~pymc_birl.analysis.policy.bayes_optimal_policy` and
        :func:`~pymc_birl.analysis.policy.cvar_policy` (which takes ``alpha`` and ``lam``).
        """
        kinds = {
            "mean": "mean_reward_policy",
            "bayes": "bayes_optimal_policy",
            "cvar": "cvar_policy",
        }
        if kind not in kinds:
            raise ValueError(f"unknown policy kind {kind!r}; valid kinds are {list(kinds)}")
        idata = self._require_fit()
        from pymc_birl.analysis import policy as _policy

        return getattr(_policy, kinds[kind])(idata, self.mdp, **kwargs)

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | Path) -> Path:
        """Write the InferenceData with the MDP, demonstrations and options to netcdf."""
        idata = self._require_fit()
        try:
            options_json = json.dumps(self.model_options)
        except TypeError as err:
            raise TypeError(
                "BIRL.save stores the model options as JSON; an option that is a callable or "
                f"a PyMC distribution cannot be saved ({err})"
            ) from None
        out = idata.copy()
        if _CONFIG_GROUP in out.groups():
            del out[_CONFIG_GROUP]
        out.add_groups({_CONFIG_GROUP: _config_dataset(self, options_json)})
        path = Path(path)
        out.to_netcdf(str(path))
        return path

    @classmethod
    def load(cls, path: str | Path) -> BIRL:
        """Restore a fitted :class:`BIRL` from a file written by :meth:`save`."""
        idata = az.from_netcdf(str(path))
        if _CONFIG_GROUP not in idata.groups():
            raise ValueError(f"{path} was not written by BIRL.save (no {_CONFIG_GROUP} group)")
        cfg = idata[_CONFIG_GROUP]
        mdp = _mdp_from_dataset(cfg)
        demos = Demonstrations(
            cfg["demo_states"].values, cfg["demo_actions"].values, cfg["demo_trajectory"].values
        )
        options = json.loads(cfg.attrs["model_options"])
        if "deterministics" in options:
            options["deterministics"] = tuple(options["deterministics"])
        birl = cls(mdp, demos, **options)
        del idata[_CONFIG_GROUP]
        birl.idata = idata
        birl.fit_method = idata.posterior.attrs.get(FIT_METHOD_ATTR)
        return birl


def _config_dataset(birl: BIRL, options_json: str) -> xr.Dataset:
    d = birl.mdp.to_dict()
    data: dict[str, Any] = {
        "demo_states": ("demo_step", birl.demonstrations.states),
        "demo_actions": ("demo_step", birl.demonstrations.actions),
        "demo_trajectory": ("demo_step", birl.demonstrations.trajectory),
        "initial_state_dist": ("mdp_state", d["initial_state_dist"]),
        "terminal_states": ("mdp_terminal", np.asarray(d["terminal_states"], dtype=np.int64)),
    }
    if d["sparse"]:
        for key in ("transition_rows", "transition_cols", "transition_data"):
            data[key] = ("mdp_nonzero", d[key])
    else:
        data["transition_matrix"] = (
            ("mdp_state", "mdp_action", "mdp_next"),
            d["transition_matrix"],
        )
    if d["feature_matrix"] is not None:
        f = d["feature_matrix"]
        dims = (
            ("mdp_state", "mdp_feature")
            if f.ndim == 2
            else ("mdp_state", "mdp_action", "mdp_feature")
        )
        data["feature_matrix"] = (dims, f)
    attrs = {
        "model_options": options_json,
        "n_states": d["n_states"],
        "n_actions": d["n_actions"],
        "discount": d["discount"],
        "sparse": int(d["sparse"]),
        "state_labels": json.dumps(d["state_labels"], default=_jsonable),
        "action_labels": json.dumps(d["action_labels"], default=_jsonable),
    }
    return xr.Dataset(data, attrs=attrs)


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, tuple):
        return list(value)
    raise TypeError(f"cannot store label {value!r}")


def _mdp_from_dataset(cfg: xr.Dataset) -> TabularMDP:
    attrs = cfg.attrs
    d: dict[str, Any] = {
        "n_states": int(attrs["n_states"]),
        "n_actions": int(attrs["n_actions"]),
        "discount": float(attrs["discount"]),
        "sparse": bool(int(attrs["sparse"])),
        "initial_state_dist": cfg["initial_state_dist"].values,
        "terminal_states": cfg["terminal_states"].values,
        "state_labels": json.loads(attrs["state_labels"]),
        "action_labels": json.loads(attrs["action_labels"]),
        "feature_matrix": cfg["feature_matrix"].values if "feature_matrix" in cfg else None,
    }
    if d["sparse"]:
        for key in ("transition_rows", "transition_cols", "transition_data"):
            d[key] = cfg[key].values
    else:
        d["transition_matrix"] = cfg["transition_matrix"].values
    return TabularMDP.from_dict(d)
