"""The state of a tuning run and its checkpoint: what ``tuning.fit`` saves and resumes.

``LoopState`` is the loop state of K members tuned at once (theta, objective, gradient,
stability radius, optimiser state, step scale, rollout count, per-iteration records);
``save_state`` / ``load_state`` write and read it through ``tuning.checkpoint`` (one atomic
``.npz``); ``check_state`` validates a checkpoint's metadata, shapes, dtypes and values before
any work, ``check_resume`` / ``check_fresh`` decide before a run whether it may continue or
start over. Every problem is a ``CheckpointError`` naming the file and the first thing wrong.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ladrc_jax.errors import InputError
from ladrc_jax.io import json_safe
from tuning.checkpoint import (
    CheckpointError,
    flatten_tree,
    load_checkpoint,
    save_checkpoint,
    unflatten_tree,
)


class LoopState(NamedTuple):
    iteration: int
    theta: Any  # (K, n)
    value: Any  # (K,)
    grad: Any  # (K, n)
    radius: Any  # (K,)
    opt_state: Any
    scale: Any  # (K,)
    rollouts: float
    elapsed: float
    rec: dict  # lists of per-iteration numpy records


def record(rec: dict, st: LoopState, accepted, scale_used, grad_norm) -> None:
    rec["objective"].append(np.asarray(st.value))
    rec["theta"].append(np.asarray(st.theta))
    rec["grad_norm"].append(np.asarray(grad_norm))
    rec["accepted"].append(np.asarray(accepted))
    rec["step_scale"].append(np.asarray(scale_used))
    rec["radius"].append(np.asarray(st.radius))
    rec["rollouts"].append(np.asarray(st.rollouts))
    rec["wall_time_s"].append(np.asarray(st.elapsed))


REC_KEYS = ("objective", "theta", "grad_norm", "accepted", "step_scale", "radius", "rollouts",
             "wall_time_s")


def state_arrays(st: LoopState) -> dict:
    arrays = {"theta": st.theta, "value": st.value, "grad": st.grad, "radius": st.radius,
              "scale": st.scale}
    arrays = {k: np.asarray(v) for k, v in arrays.items()}
    arrays.update(flatten_tree("opt_", st.opt_state))
    for k in REC_KEYS:
        arrays[f"rec_{k}"] = np.stack(st.rec[k])
    return arrays


def run_fingerprint(objective, param, k, meta) -> dict:
    fp = {"kind": param.kind, "names": list(param.names), "members": int(k),
          "scenarios": list(objective.names), "n_steps": int(objective.n_steps),
          "user": meta or {}}
    return json.loads(json.dumps(json_safe(fp), allow_nan=False))  # as it reads back


def save_state(path, st: LoopState, fingerprint, mode, rpg, stop_reason):
    meta = {"iteration": st.iteration, "rollouts": st.rollouts, "elapsed": st.elapsed,
            "mode": mode, "rollouts_per_grad": rpg, "stop_reason": stop_reason,
            "fingerprint": fingerprint}
    save_checkpoint(path, state_arrays(st), meta)


# shapes of the state arrays and (after the iteration axis) of the records; K members,
# n free coordinates
_STATE_SHAPES = {"theta": ("K", "n"), "value": ("K",), "grad": ("K", "n"), "radius": ("K",),
                 "scale": ("K",)}
_REC_SHAPES = {"objective": ("K",), "theta": ("K", "n"), "grad_norm": ("K",),
               "accepted": ("K",), "step_scale": ("K",), "radius": ("K",), "rollouts": (),
               "wall_time_s": ()}


def _meta_number(path, meta, key, *, integer=False, lo=0.0, lo_open=False):
    v = meta.get(key)
    ok_type = isinstance(v, int) if integer else isinstance(v, (int, float))
    if not ok_type or isinstance(v, bool) or not np.isfinite(v) or v < lo or (lo_open and
                                                                            v == lo):
        want = "an integer" if integer else "a finite number"
        raise CheckpointError(path, f"metadata {key!r} is {v!r}; expected {want}"
                              f" {'>' if lo_open else '>='} {lo:g}")
    return v


def check_state(path, arrays: dict, meta: dict) -> tuple[int, int]:
    """Check that a checkpoint holds one consistent run state, before anything is computed.

    The metadata types and ranges (iteration, rollouts, mode, ...), the state arrays' shapes
    (K members, n coordinates) and dtypes, finite values, one record per iteration 0 ..
    ``iteration``, and the state equal to the last record. ``CheckpointError`` naming the
    first problem.

    Returns
    -------
    (K, n).
    """
    it = _meta_number(path, meta, "iteration", integer=True)
    _meta_number(path, meta, "rollouts")
    _meta_number(path, meta, "elapsed")
    _meta_number(path, meta, "rollouts_per_grad", lo_open=True)
    if meta.get("mode") not in ("forward", "reverse"):
        raise CheckpointError(path, f"metadata 'mode' is {meta.get('mode')!r}; expected"
                              " 'forward' or 'reverse'")
    if not isinstance(meta.get("fingerprint"), dict):
        raise CheckpointError(path, "metadata 'fingerprint' is missing")
    names = list(_STATE_SHAPES) + [f"rec_{k}" for k in _REC_SHAPES]
    missing = [k for k in names if k not in arrays]
    if missing:
        raise CheckpointError(path, f"array(s) {missing} missing")
    theta = arrays["theta"]
    if theta.ndim != 2 or 0 in theta.shape:
        raise CheckpointError(path, f"'theta' has shape {theta.shape}; expected (K, n)")
    k, n = theta.shape
    sizes = {"K": k, "n": n}

    def check(name, a, shape, kinds):
        want = tuple(sizes.get(d, d) for d in shape)
        if a.shape != want:
            raise CheckpointError(path, f"{name!r} has shape {a.shape}; expected {want}"
                                  f" (iteration {it}, {k} member(s), {n} coordinate(s))")
        if a.dtype.kind not in kinds:
            raise CheckpointError(path, f"{name!r} has dtype {a.dtype}; expected a float array")

    if theta.dtype.kind != "f":
        raise CheckpointError(path, f"'theta' has dtype {theta.dtype}; expected a float array")
    for key, shape in _STATE_SHAPES.items():
        check(key, arrays[key], shape, "f")
    for key, shape in _REC_SHAPES.items():
        check(f"rec_{key}", arrays[f"rec_{key}"], (it + 1, *shape), "b" if key == "accepted"
              else "f")
    for key in ("theta", "grad", "radius", "scale", "rec_theta", "rec_rollouts"):
        if not np.all(np.isfinite(arrays[key])):
            raise CheckpointError(path, f"{key!r} holds NaN or inf")
    if not np.array_equal(theta, arrays["rec_theta"][-1]):
        raise CheckpointError(path, f"'theta' differs from the record of iteration {it}")
    if not np.allclose(arrays["rec_rollouts"][-1], meta["rollouts"]):
        raise CheckpointError(path, f"metadata 'rollouts' {meta['rollouts']!r} differs from"
                              f" the record of iteration {it}")
    return k, n


def check_resume(path, mode: str = "auto", steps: int | None = None) -> dict:
    """Before any work: ``path`` is a usable checkpoint (``check_state``) that a resume with
    ``mode`` and ``steps`` can continue; returns its metadata. ``CheckpointError`` for an
    unusable file, ``InputError`` for a mode or step count it cannot continue with."""
    if not Path(path).is_file():
        raise InputError(f"argument --resume: no checkpoint {str(path)!r} to resume from")
    arrays, meta = load_checkpoint(path)
    check_state(path, arrays, meta)
    _check_continuation(path, meta, mode, steps)
    return meta


def _check_continuation(path, meta: dict, mode: str, steps: int | None) -> None:
    if mode not in ("auto", meta["mode"]):
        raise InputError(f"checkpoint {path} was written in {meta['mode']} mode; mode={mode!r}"
                         f" is not allowed on resume (give {meta['mode']!r} or 'auto')")
    if steps is not None and meta["iteration"] > steps:
        raise InputError(f"checkpoint {path} is at iteration {meta['iteration']}, beyond"
                         f" steps={steps}; allowed steps >= {meta['iteration']}")


def check_fresh(path, force: bool = False) -> None:
    """Before a run that starts over: refuse to replace the checkpoint ``path`` of an earlier
    run (``InputError``) unless ``force``, which removes it."""
    path = Path(path)
    if path.exists() and not force:
        raise InputError(f"checkpoint {path} of an earlier run exists; continue it with"
                         " --resume, or remove it to start over")
    if force:
        path.unlink(missing_ok=True)


def load_state(path, fingerprint, opt_template, dtype, steps, mode):
    arrays, meta = load_checkpoint(path)
    k, n = check_state(path, arrays, meta)
    saved = meta["fingerprint"]
    if saved != fingerprint:
        diff = sorted(k for k in set(saved) | set(fingerprint)
                      if saved.get(k) != fingerprint.get(k))
        raise InputError(f"checkpoint {str(path)!r} belongs to a different run (differs in"
                         f" {diff}); remove it or drop --resume")
    _check_continuation(path, meta, mode, steps)
    want = tuple(np.shape(jax.tree_util.tree_leaves(opt_template)[0]))[:1]
    if (k,) != want or np.dtype(arrays["theta"].dtype) != np.dtype(dtype):
        raise InputError(f"checkpoint {path} holds {k} member(s) of {n} coordinates in"
                         f" {arrays['theta'].dtype}; this run has {want[0]} in"
                         f" {np.dtype(dtype)}")
    try:
        opt_state = unflatten_tree("opt_", arrays, opt_template)
    except InputError as exc:
        raise CheckpointError(path, str(exc)) from None
    rec = {key: list(arrays[f"rec_{key}"]) for key in REC_KEYS}
    st = LoopState(int(meta["iteration"]), jnp.asarray(arrays["theta"], dtype),
                    jnp.asarray(arrays["value"], dtype), jnp.asarray(arrays["grad"], dtype),
                    jnp.asarray(arrays["radius"], dtype), opt_state,
                    jnp.asarray(arrays["scale"], dtype), float(meta["rollouts"]),
                    float(meta["elapsed"]), rec)
    return st, meta
