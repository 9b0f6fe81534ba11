"""koala from Python: scenarios, rendered frames, datasets, maps, localization and metrics.

Every call runs koala's own Rust code (the workspace's crates, through the extension module
``koala._koala``); arrays are numpy, structured results are plain dicts. Errors are
:class:`KoalaError`, whose message names the file and the field.

>>> import koala
>>> s = koala.Scenario("ci-small")
>>> frame = s.render(0.05, 0.05, 0.0)
>>> frame.rgb.shape, frame.classes.shape
((480, 632, 3), (480, 632))
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Any, Iterable, Iterator, Optional, Sequence, Tuple, Union

import numpy as np

from . import _koala
from ._koala import KoalaError

__version__ = _koala.__version__

__all__ = [
    "Dataset",
    "Frame",
    "KoalaError",
    "Localizer",
    "Map",
    "Predictions",
    "Scenario",
    "build_map",
    "builtins",
    "evaluate",
    "native_simd",
]

Pose = Tuple[float, float, float]
PathLike = Union[str, "os.PathLike[str]"]


@dataclass(frozen=True)
class Frame:
    """One camera frame.

    ``rgb`` is ``(height, width, 3)`` uint8 sRGB; ``classes`` is ``(height, width)`` uint8
    (0 black matrix, 1 red, 2 green, 3 blue, 4 white) and ``ids`` ``(height, width)`` uint64
    (the granule under each pixel, 0 on the matrix), both ``None`` without labels. Poses are
    ``world_from_camera`` as ``(x_m, y_m, yaw_rad)``: ``pose`` the exact one, ``recorded``
    the motion-capture one (``None`` when there is none).
    """

    index: int
    t_s: float
    pose: Pose
    recorded: Optional[Pose]
    rgb: np.ndarray
    classes: Optional[np.ndarray]
    ids: Optional[np.ndarray]


def _frame(t: tuple) -> Frame:
    index, t_s, pose, recorded, width, height, rgb, classes, ids = t
    shape = (height, width)
    return Frame(
        index=index,
        t_s=t_s,
        pose=pose,
        recorded=recorded,
        rgb=np.frombuffer(rgb, dtype=np.uint8).reshape(shape + (3,)),
        classes=None if classes is None else np.frombuffer(classes, dtype=np.uint8).reshape(shape),
        ids=None if ids is None else np.frombuffer(ids, dtype="<u8").reshape(shape),
    )


def _paths(paths: Union[PathLike, Iterable[PathLike]]) -> list:
    if isinstance(paths, (str, os.PathLike)):
        return [os.fspath(paths)]
    return [os.fspath(p) for p in paths]


def _settings(settings: Optional[dict]) -> Optional[str]:
    return None if settings is None else json.dumps(settings)


def _wrapped(cls, inner):
    """An instance of the wrapper ``cls`` around the extension's object ``inner``."""
    obj = cls.__new__(cls)
    obj._inner = inner
    return obj


def builtins() -> list:
    """The built-in scenarios' names, smallest first."""
    return list(_koala.builtins())


def native_simd() -> str:
    """The instruction set koala's inner loops run with: ``"avx2"``, or ``"baseline"`` on a CPU
    without AVX2 or when ``KOALA_NATIVE_SIMD=off`` was set before ``import koala`` (the same
    results either way)."""
    return _koala.native_simd()


class Scenario:
    """A resolved, validated scenario: a built-in name or a TOML file's path.

    Scenarios are values: :meth:`with_field` returns an edited copy, checked as a whole.
    """

    def __init__(self, name_or_path: PathLike):
        self._inner = _koala.Scenario.load(os.fspath(name_or_path))

    @classmethod
    def from_toml(cls, text: str, origin: str = "<string>") -> "Scenario":
        """A scenario from TOML text (``origin`` names it in errors)."""
        return _wrapped(cls, _koala.Scenario.from_toml(text, origin))

    @property
    def name(self) -> str:
        return self._inner.name

    @property
    def description(self) -> str:
        return self._inner.description

    @property
    def seed(self) -> int:
        return self._inner.seed

    def to_toml(self) -> str:
        """The resolved TOML; :meth:`from_toml` loads it back to an equal scenario."""
        return self._inner.to_toml()

    def get(self, field: str) -> Any:
        """A dotted field of the resolved scenario, e.g. ``camera.timing.exposure_s``; one
        value per table inside an array of tables (``mapping.cell_m``)."""
        return json.loads(self._inner.get_json(field))

    def with_field(self, field: str, value: Any) -> "Scenario":
        """A copy with ``field`` set to ``value``, with ``koala sweep --set``'s rules: an
        unknown field or an out-of-range value raises :class:`KoalaError` naming it."""
        return _wrapped(Scenario, self._inner.with_json(field, json.dumps(value)))

    def runs(self) -> list:
        """The runs: dicts of name, kind (mapping or evaluation), group, seed, frame_stride,
        wear."""
        return json.loads(self._inner.runs_json())

    def render(
        self,
        x_m: float,
        y_m: float,
        yaw_rad: float,
        *,
        frame: int = 0,
        labels: bool = True,
        clean: bool = False,
        worn: bool = False,
    ) -> Frame:
        """The camera at rest at ``(x_m, y_m, yaw_rad)``: the bytes that ``koala render
        --pose x,y,yaw_deg --frame FRAME`` writes. ``frame`` selects the noise stream;
        ``clean`` switches every camera effect off; ``worn`` draws the floor with wear."""
        return _frame(_koala.render(self._inner, x_m, y_m, yaw_rad, frame, labels, clean, worn))

    def frames(self, run: str, *, labels: Optional[bool] = None) -> "RunFrames":
        """A run's frames rendered in memory, in order: the frames, poses and masks ``koala
        synth`` writes for it. ``labels`` defaults to the scenario's ``dataset.labels``."""
        return RunFrames(_koala.RunFrames(self._inner, run, labels))

    def synthesize(
        self,
        out: PathLike,
        *,
        runs: Optional[Sequence[str]] = None,
        format: Optional[str] = None,
        jobs: Optional[int] = None,
        overwrite: bool = False,
    ) -> list:
        """Writes the datasets as ``koala synth`` does (``format``: mcap, ros2 or folder;
        complete runs are kept unless ``overwrite``). One dict per run: name, kind, path,
        frames, skipped."""
        text = _koala.synthesize(
            self._inner, os.fspath(out), None if runs is None else list(runs), format, jobs, overwrite
        )
        return json.loads(text)

    def run(self, methods: Sequence[str] = ("seg-sim-3",), *, models: Optional[PathLike] = None) -> list:
        """The whole experiment in memory, as ``koala run``: one report dict per method
        (TSR, PSR and errors per run, per area group and overall)."""
        models = None if models is None else os.fspath(models)
        return json.loads(_koala.run_scenario(self._inner, list(methods), models))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Scenario) and self._inner == other._inner

    def __repr__(self) -> str:
        return repr(self._inner)


class RunFrames:
    """An iterator over a run's frames (:class:`Frame`), rendered as they are asked for."""

    def __init__(self, inner):
        self._inner = inner

    def __len__(self) -> int:
        return len(self._inner)

    def __iter__(self) -> Iterator[Frame]:
        return self

    def __next__(self) -> Frame:
        return _frame(next(self._inner))


class Dataset:
    """A dataset on disk: an MCAP file, a ROS 2 bag or a folder, koala's or a robot's
    (docs/ros2.md). Validated when opened; frames are decoded on a reader thread."""

    def __init__(self, path: PathLike):
        self._inner = _koala.Dataset(os.fspath(path))

    @property
    def path(self) -> str:
        return os.fspath(self._inner.path)

    @property
    def format(self) -> str:
        return self._inner.format

    @property
    def meta(self) -> dict:
        """Run name and kind, seed, frame and mocap rates, calibration, the scenario TOML."""
        return json.loads(self._inner.meta_json())

    def __len__(self) -> int:
        return len(self._inner)

    def poses(self) -> dict:
        """Every frame's poses without an image: ``index`` (n,), ``t_s`` (n,), ``exact``
        (n, 3) and ``recorded`` (n, 3), NaN where a frame has no recorded pose."""
        rows = self._inner.poses()
        nan = (float("nan"),) * 3
        return {
            "index": np.array([r[0] for r in rows], dtype=np.uint64),
            "t_s": np.array([r[1] for r in rows], dtype=np.float64),
            "exact": np.array([r[2] for r in rows], dtype=np.float64).reshape(-1, 3),
            "recorded": np.array([r[3] or nan for r in rows], dtype=np.float64).reshape(-1, 3),
        }

    def mocap(self) -> np.ndarray:
        """The motion-capture samples, ``(n, 4)``: t_s, x_m, y_m, yaw_rad."""
        return np.array(self._inner.mocap(), dtype=np.float64).reshape(-1, 4)

    def __iter__(self) -> Iterator[Frame]:
        return (_frame(t) for t in self._inner.frames())


class Map:
    """A KOALA map: from :func:`build_map`, or a map file (full or compact) by its path."""

    def __init__(self, path: PathLike):
        self._inner = _koala.Map.open(os.fspath(path))

    @property
    def method(self) -> str:
        return self._inner.method

    def __len__(self) -> int:
        return len(self._inner)

    def save(self, path: PathLike) -> None:
        """Writes a full map file (``koala localize --map`` reads it)."""
        self._inner.save(os.fspath(path))

    def keypoints(self) -> np.ndarray:
        """``(n, 4)``: x_m, y_m, member count, spread in metres, per map keypoint."""
        return np.array(self._inner.keypoints(), dtype=np.float64).reshape(-1, 4)

    @property
    def stats(self) -> dict:
        """Build statistics: frames, keypoints, clusters, what was dropped, the map's source."""
        return json.loads(self._inner.stats_json())

    def __repr__(self) -> str:
        return repr(self._inner)


def build_map(
    datasets: Union[PathLike, Iterable[PathLike]],
    method: str = "seg-sim-3",
    *,
    models: Optional[PathLike] = None,
    options: Optional[dict] = None,
) -> Map:
    """The map of mapping datasets, as ``koala map``. ``options`` overrides the defaults:
    ``frame_step``, ``map`` (clustering), ``outliers``."""
    models = None if models is None else os.fspath(models)
    return _wrapped(Map, _koala.build_map(_paths(datasets), method, models, _settings(options)))


class Predictions:
    """Every localized frame's prediction (``koala localize``'s CSV)."""

    COLUMNS = ("run", "index", "t_s", "pose", "keypoints", "matches", "inliers", "failure",
               "extract_ms", "knn_ms", "ransac_ms")

    def __init__(self, inner):
        self._inner = inner

    @classmethod
    def load(cls, path: PathLike) -> "Predictions":
        return cls(_koala.Predictions.load(os.fspath(path)))

    def save(self, path: PathLike) -> None:
        self._inner.save(os.fspath(path))

    def __len__(self) -> int:
        return len(self._inner)

    def rows(self) -> list:
        """One dict per frame, with :attr:`COLUMNS`; ``pose`` is ``None`` without a
        prediction, and ``failure`` then says why."""
        return [dict(zip(self.COLUMNS, r)) for r in self._inner.rows()]

    def arrays(self) -> dict:
        """The columns as numpy arrays; ``pose`` is ``(n, 3)`` with NaN rows where there is
        no prediction."""
        rows = self._inner.rows()
        nan = (float("nan"),) * 3
        out = {
            "run": np.array([r[0] for r in rows], dtype=object),
            "index": np.array([r[1] for r in rows], dtype=np.uint64),
            "t_s": np.array([r[2] for r in rows], dtype=np.float64),
            "pose": np.array([r[3] or nan for r in rows], dtype=np.float64).reshape(-1, 3),
        }
        for i, name in enumerate(self.COLUMNS[4:7], start=4):
            out[name] = np.array([r[i] for r in rows], dtype=np.int64)
        out["failure"] = np.array([r[7] for r in rows], dtype=object)
        for i, name in enumerate(self.COLUMNS[8:], start=8):
            out[name] = np.array([r[i] for r in rows], dtype=np.float64)
        return out


class Localizer:
    """A map with its extractor and estimation settings.

    ``map`` is a :class:`Map` (copied) or a map file's path. The settings start from the
    ``[estimate]`` stored in ``datasets`` (as ``koala localize`` does), else the paper's;
    ``estimate`` overrides keys: ``k``, ``filter`` ("mode" or "vote"), ``min_inliers``,
    ``index``, ``mode``, ``ransac``, ``vote``.
    """

    def __init__(
        self,
        map: Union[Map, PathLike],
        *,
        datasets: Optional[Iterable[PathLike]] = None,
        models: Optional[PathLike] = None,
        estimate: Optional[dict] = None,
    ):
        inner_map = map._inner if isinstance(map, Map) else os.fspath(map)
        self._inner = _koala.Localizer(
            inner_map,
            None if datasets is None else _paths(datasets),
            None if models is None else os.fspath(models),
            _settings(estimate),
        )

    @property
    def estimate(self) -> dict:
        return json.loads(self._inner.estimate_json())

    def localize(self, datasets: Union[PathLike, Iterable[PathLike]]) -> Predictions:
        """Every frame of the evaluation datasets, localized."""
        return Predictions(self._inner.localize(_paths(datasets)))


def evaluate(predictions: Predictions, datasets: Union[PathLike, Iterable[PathLike]]) -> dict:
    """The paper's metrics against the exact poses in ``datasets``, as ``koala eval``: TSR
    (within 10 cm and 20°), PSR and errors per run, per area group and overall."""
    return json.loads(_koala.evaluate(predictions._inner, _paths(datasets)))
