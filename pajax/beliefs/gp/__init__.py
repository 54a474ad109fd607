"""Gaussian-process belief over an H x W grid: prior, incremental posterior, sampling.

By concept:

* :mod:`~pajax.beliefs.gp.prior`: the zero-mean grid prior (:class:`GridGP`,
  :func:`grid_gp`), its offset table, and the jitter ``JITTER``;
* :mod:`~pajax.beliefs.gp.posterior`: :class:`GPBelief` with rank-one conditioning
  (:func:`condition`, :func:`condition_many`), mean/variance, the direct solve;
* :mod:`~pajax.beliefs.gp.path`: the belief plus the K points of one tree path
  (:func:`condition_path`, :func:`path_conditional`, :func:`sample_path_at`), and a
  path grown one point at a time (:class:`PathFactor`, :func:`path_factor`,
  :func:`path_predict`, :func:`path_factor_extend`) and its mean everywhere
  (:func:`path_mean`);
* :mod:`~pajax.beliefs.gp.field`: one draw of the whole field (:func:`sample_field`);
* :mod:`~pajax.beliefs.gp.fit`: hyperparameters by marginal likelihood (optax).

Every public name is re-exported here: ``from pajax.beliefs import gp as gpb``.
"""

from pajax.beliefs.gp.field import FieldEmbedding, field_embedding, sample_field
from pajax.beliefs.gp.fit import HyperparameterFit, fit_hyperparameters, log_marginal_likelihood
from pajax.beliefs.gp.path import (
    PathFactor,
    PathPoint,
    condition_path,
    path_conditional,
    path_factor,
    path_factor_extend,
    path_mean,
    path_noise_var,
    path_predict,
    sample_path_at,
    sample_point,
)
from pajax.beliefs.gp.posterior import (
    GPBelief,
    condition,
    condition_many,
    init_belief,
    mark_invalid,
    posterior_mean_var,
    predict,
    sample_at,
)
from pajax.beliefs.gp.prior import JITTER, GridGP, grid_gp

__all__ = [
    "JITTER",
    "FieldEmbedding",
    "GPBelief",
    "GridGP",
    "HyperparameterFit",
    "PathFactor",
    "PathPoint",
    "condition",
    "condition_many",
    "condition_path",
    "field_embedding",
    "fit_hyperparameters",
    "grid_gp",
    "init_belief",
    "mark_invalid",
    "log_marginal_likelihood",
    "path_conditional",
    "path_factor",
    "path_factor_extend",
    "path_mean",
    "path_noise_var",
    "path_predict",
    "posterior_mean_var",
    "predict",
    "sample_at",
    "sample_field",
    "sample_path_at",
    "sample_point",
]
