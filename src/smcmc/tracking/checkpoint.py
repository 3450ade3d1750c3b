"""Checkpoints of a :class:`~smcmc.tracking.streaming.Tracker`: what :meth:`Tracker.save` and
:meth:`Tracker.load` write and read.

A checkpoint is an uncompressed NPZ archive, written atomically (a temporary file in the same
folder, flushed to disk, then renamed over the target) and read with ``allow_pickle=False``:

- ``header``: a JSON record (a 0-d string array): the format's name (:data:`FORMAT`) and
  version (:data:`VERSION`), the smcmc version that wrote it, the method, its options as
  resolved, ``n_iter``, ``n_burn``, the root seed (entropy and spawn key), the model (the
  scenario archives' model record, :func:`smcmc.data.io.model_to_record`, and a clutter map's
  :meth:`~smcmc.models.ClutterMap.to_dict`), the scans done, the last time stamp, the
  names of the state's arrays and the caller's ``meta``;
- ``prior_mean``, ``prior_cov`` and ``state.<name>`` for each array of the method's state
  between scans (the particles, or a Gaussian's mean and covariance): float64 arrays;
- ``checksum``: the SHA-256 of the header's text and of every array's name, dtype, shape and
  bytes (:func:`_digest`).

A file that is not such an archive, lacks or adds a member, fails its checksum, or holds a
format version newer than this one is refused with a ``ValueError`` that names the file and
what is wrong; so is one whose content does not make a tracker (checked as the constructor
checks its arguments). The seed's streams depend only on its entropy and spawn key, and each
scan's on its index, so the restored tracker goes on with the numbers the saved one would have
given.

The functions here take a tracker (:func:`save_tracker`) or the tracker class to build
(:func:`load_tracker`) from their caller, so that this module stays below
:mod:`smcmc.tracking.streaming`, which calls them.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from smcmc import limits
from smcmc._version import __version__
from smcmc.atomic import atomic_write
from smcmc.data.io import model_from_record, model_to_record
from smcmc.models.base import PoissonClutterLikelihood, TrackingModel
from smcmc.models.clutter_map import ClutterMap, MappedClutterLikelihood
from smcmc.models.superposition import MultiTargetLikelihood
from smcmc.tracking.result import to_jsonable

#: The format's name, the first thing a reader checks.
FORMAT = "smcmc-tracker-checkpoint"
#: The format's version; a reader refuses a newer one.
VERSION = 1
#: How every zip archive (so every NPZ archive) starts.
ZIP_MAGIC = b"PK\x03\x04"
#: The header's keys.
HEADER_KEYS = frozenset({
    "format", "version", "smcmc", "method", "options", "n_iter", "n_burn", "seed", "model",
    "clutter_map", "prior_shape", "scans_done", "time", "timed", "state", "meta",
})


def _digest(header: str, arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    h.update(FORMAT.encode())
    h.update(b"\0header\0")
    h.update(header.encode("utf-8"))
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"\0{name}\0{a.dtype.str}\0{a.shape}\0".encode())
        h.update(a.tobytes())
    return h.hexdigest()


# --- the model -------------------------------------------------------------------------------


def _model_records(model: TrackingModel) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """The model as the scenario archives' record, plus its clutter map's if it has one;
    ``ValueError`` for a measurement model that has no record (one of your own)."""
    meas = model.measurement
    if type(meas) not in (PoissonClutterLikelihood, MappedClutterLikelihood,
                          MultiTargetLikelihood):
        raise ValueError(
            f"a checkpoint stores the package's measurement models (uniform clutter, clutter "
            f"maps, several targets); this tracker's is a {type(meas).__name__}"
        )
    cmap = getattr(meas, "clutter_map", None)
    if cmap is not None and not isinstance(cmap, ClutterMap):
        raise ValueError(
            f"a checkpoint stores clutter maps (ClutterMap); this tracker's clutter intensity is "
            f"a {type(cmap).__name__}, which has no record"
        )
    record = model_to_record(model)
    maprec = None if cmap is None else cmap.to_dict()
    # What is written must read back as the same model, or the numbers would change.
    back = _rebuild(model_from_record(json.loads(json.dumps(record)), "checkpoint"), maprec)
    if back != model:
        raise ValueError("the tracker's model does not round-trip through a checkpoint record")
    return record, maprec


def _rebuild(uniform: TrackingModel, maprec: dict[str, Any] | None) -> TrackingModel:
    """The model of a record (its uniform clutter replaced by the map, when there is one)."""
    if maprec is None:
        return uniform
    cmap = ClutterMap.from_dict(maprec)
    meas = uniform.measurement
    if isinstance(meas, MultiTargetLikelihood):
        new: Any = MultiTargetLikelihood(meas.lambda_targets, meas.meas_covs, clutter_map=cmap)
    else:
        new = MappedClutterLikelihood(meas.lambda_target, cmap, meas.meas_cov)
    return TrackingModel(uniform.motion, new)


# --- the seed --------------------------------------------------------------------------------


def _seed_record(seed: np.random.SeedSequence) -> dict[str, Any]:
    entropy = seed.entropy
    if isinstance(entropy, (int, np.integer)):
        ent: Any = str(int(entropy))
    else:
        ent = [str(int(e)) for e in np.asarray(entropy).ravel()]
    return {"entropy": ent, "spawn_key": [int(x) for x in seed.spawn_key]}


def _seed_of(record: Any) -> np.random.SeedSequence:
    if not isinstance(record, dict) or set(record) != {"entropy", "spawn_key"}:
        raise ValueError("field 'seed' must be a record of entropy and spawn_key")
    ent, key = record["entropy"], record["spawn_key"]
    try:
        entropy: Any = int(ent) if isinstance(ent, str) else [int(e) for e in ent]
        spawn_key = tuple(int(x) for x in key)
        if not isinstance(key, list) or any(isinstance(x, bool) for x in key):
            raise TypeError
        return np.random.SeedSequence(entropy=entropy, spawn_key=spawn_key)
    except (TypeError, ValueError):
        raise ValueError(
            f"field 'seed' holds no seed (entropy {str(ent)[:40]!r}, spawn key {str(key)[:40]})"
        ) from None


# --- writing ---------------------------------------------------------------------------------


def save_tracker(tracker, path: str | Path, meta: dict[str, Any] | None = None) -> None:
    """Write ``tracker``'s checkpoint to ``path`` (module docstring)."""
    path = Path(path)
    record, maprec = _model_records(tracker.model)
    state = tracker._state
    meta = {} if meta is None else meta
    if not isinstance(meta, dict):
        raise ValueError(f"meta must be a dict, got {type(meta).__name__}")
    header = {
        "format": FORMAT,
        "version": VERSION,
        "smcmc": __version__,
        "method": tracker.method,
        "options": to_jsonable(tracker.options),
        "n_iter": tracker.n_iter,
        "n_burn": tracker.n_burn,
        "seed": _seed_record(tracker.seed),
        "model": record,
        "clutter_map": maprec,
        "prior_shape": list(np.shape(tracker.prior_mean)),
        "scans_done": tracker.scans_done,
        "time": tracker.time,
        "timed": tracker._timed,
        "state": sorted(state),
        "meta": meta,
    }
    try:
        text = json.dumps(header, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"checkpoint {str(path)!r}: the header is not JSON ({exc})") from None
    arrays = {
        "prior_mean": np.ascontiguousarray(tracker.prior_mean, dtype=np.float64),
        "prior_cov": np.ascontiguousarray(tracker.prior_cov, dtype=np.float64),
        **{f"state.{k}": np.ascontiguousarray(a, dtype=np.float64) for k, a in state.items()},
    }
    checksum = _digest(text, arrays)

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            # A file object, not a name: np.savez would append ".npz" to a name without it.
            np.savez(f, header=np.array(text), checksum=np.array(checksum), **arrays)
            f.flush()
            os.fsync(f.fileno())

    atomic_write(path, write)


# --- reading ---------------------------------------------------------------------------------


def _refuse(where: str, what: str) -> ValueError:
    return ValueError(f"checkpoint {where}: {what}")


def _read_members(path: Path, where: str) -> dict[str, np.ndarray]:
    if not path.exists():
        raise FileNotFoundError(f"checkpoint {where} does not exist")
    if not path.is_file():
        raise _refuse(where, "is not a file")
    with open(path, "rb") as fh:
        magic = fh.read(len(ZIP_MAGIC))
    if magic != ZIP_MAGIC:
        what = "an empty file" if not magic else "the file does not start as a zip archive"
        raise _refuse(where, f"not a tracker checkpoint (not an NPZ archive: {what})")
    limits.check_npz_file(path, f"checkpoint {where}")
    try:
        with np.load(path, allow_pickle=False) as f:
            return {k: np.asarray(f[k]) for k in f.files}
    except Exception as exc:  # zip, npy-header, pickle and OS errors all mean "not readable"
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise _refuse(
            where, f"truncated or corrupt (the NPZ archive cannot be read: {reason[:200]})"
        ) from None


def load_tracker(path: str | Path, tracker_cls):
    """The tracker the checkpoint at ``path`` holds, an instance of ``tracker_cls``
    (:meth:`Tracker.load <smcmc.tracking.streaming.Tracker.load>` passes its class)."""
    path = Path(path)
    where = repr(str(path))
    fields = _read_members(path, where)
    if "header" not in fields or "checksum" not in fields:
        raise _refuse(where, "not a tracker checkpoint (no header or checksum member)")
    hdr, chk = fields.pop("header"), fields.pop("checksum")
    if hdr.ndim != 0 or hdr.dtype.kind != "U" or chk.ndim != 0 or chk.dtype.kind != "U":
        raise _refuse(where, "not a tracker checkpoint (header or checksum is not text)")
    text = str(hdr.item())
    try:
        header = json.loads(text)
    except json.JSONDecodeError as exc:
        raise _refuse(where, f"the header is not valid JSON ({exc.msg})") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        got = header.get("format") if isinstance(header, dict) else None
        raise _refuse(where, f"not a tracker checkpoint (format {got!r}, expected {FORMAT!r})")
    version = header.get("version")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise _refuse(where, f"format version {version!r} is not a positive integer")
    if version > VERSION:
        raise _refuse(
            where, f"format version {version} is newer than this smcmc reads ({VERSION}); "
            "written by a newer smcmc"
        )
    if str(chk.item()) != _digest(text, fields):
        raise _refuse(where, "checksum mismatch: the file is corrupt or was altered")
    # From here the content is what a writer of this format wrote; still check what it says.
    try:
        return _tracker_of(header, fields, where, tracker_cls)
    except ValueError as exc:
        msg = str(exc)
        if msg.startswith(f"checkpoint {where}"):
            raise
        raise _refuse(where, msg) from None


def _tracker_of(header: dict, fields: dict, where: str, tracker_cls):
    missing = sorted(HEADER_KEYS - set(header))
    unknown = sorted(set(header) - HEADER_KEYS)
    if missing or unknown:
        raise ValueError(
            "the header " + "; ".join(
                x for x in (
                    f"lacks {', '.join(missing)}" if missing else "",
                    f"has unknown {', '.join(unknown)}" if unknown else "",
                ) if x
            )
        )
    names = header["state"]
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise ValueError("field 'state' must list the state's array names")
    expected = {"prior_mean", "prior_cov", *(f"state.{n}" for n in names)}
    if set(fields) != expected:
        extra = sorted(set(fields) - expected)
        lack = sorted(expected - set(fields))
        raise ValueError(f"members differ from the header's (missing {lack}, extra {extra})")
    for name, a in fields.items():
        if a.dtype != np.float64:
            raise ValueError(f"member {name!r} must be float64, got {a.dtype}")
    model = _rebuild(
        model_from_record(header["model"], "model record"),
        None if header["clutter_map"] is None else header["clutter_map"],
    )
    options = header["options"]
    if not isinstance(options, dict):
        raise ValueError("field 'options' must be a record")
    tracker = tracker_cls(
        model, fields["prior_mean"], fields["prior_cov"], method=header["method"],
        seed=_seed_of(header["seed"]), n_iter=header["n_iter"], n_burn=header["n_burn"],
        **options,
    )
    # The state must have the shapes a tracker of this method and setup starts with.
    template = tracker._state
    if sorted(template) != sorted(names):
        raise ValueError(
            f"the state holds {', '.join(sorted(names))}; method {header['method']!r} keeps "
            f"{', '.join(sorted(template))}"
        )
    state = {}
    for name, ref in template.items():
        a = fields[f"state.{name}"]
        if a.shape != ref.shape:
            raise ValueError(
                f"state {name!r} has shape {a.shape}, expected {ref.shape} for this method, "
                "setup and n_iter - n_burn"
            )
        if not np.all(np.isfinite(a)):
            raise ValueError(f"state {name!r} holds values that are not finite")
        state[name] = np.ascontiguousarray(a)
    k = header["scans_done"]
    if isinstance(k, bool) or not isinstance(k, int) or k < 0:
        raise ValueError(f"field 'scans_done' must be a non-negative integer, got {k!r}")
    t, timed = header["time"], header["timed"]
    if timed not in (None, True, False):
        raise ValueError(f"field 'timed' must be true, false or null, got {timed!r}")
    if t is not None and (isinstance(t, bool) or not isinstance(t, (int, float))
                          or not math.isfinite(t)):
        raise ValueError(f"field 'time' must be a finite number or null, got {t!r}")
    if (t is not None) != bool(timed) or (k == 0) != (timed is None):
        raise ValueError(
            f"fields 'time' ({t!r}), 'timed' ({timed!r}) and 'scans_done' ({k}) disagree"
        )
    meta = header["meta"]
    if not isinstance(meta, dict):
        raise ValueError("field 'meta' must be a record")
    tracker._state = state
    tracker._k = k
    tracker._time = None if t is None else float(t)
    tracker._timed = timed
    tracker.meta = meta
    return tracker
