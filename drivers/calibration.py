"""Camera calibration files: OpenCV's own ``cv2.FileStorage`` format (YAML or JSON).

A perspective camera is stored the way OpenCV's calibration sample and
``cv2.FileStorage.write`` store it::

    image_width: 640
    image_height: 480
    camera_matrix: !!opencv-matrix        # or "K"
       rows: 3
       cols: 3
       dt: d
       data: [ fx, 0., cx, 0., fy, cy, 0., 0., 1. ]
    distortion_coefficients: !!opencv-matrix   # or "D": (k1, k2, p1, p2[, k3]), optional
       ...

Matrices may also be plain (nested) sequences of numbers, e.g. ``"K": [[fx, 0, cx], ...]``
in JSON.

A central catadioptric camera (:class:`~foveate.control.cameras.Catadioptric`) adds a map
``mirror``, in one of these forms:

* ``type`` ∈ {``parabolic``, ``hyperbolic``, ``elliptical``, ``planar``} with the mirror
  parameters of Table 3 of the paper: ``p`` (parabolic: latus rectum ``4p``), ``d`` and
  ``p`` (hyperbolic and elliptical: foci distance ``d``, latus rectum ``4p``), none
  (planar);
* ``l`` and ``m``, the parameters of the unified model directly (optionally with ``type``,
  which must then agree with them). This is what :func:`save_camera` writes, since only
  ``l`` and ``m`` survive in a :class:`Catadioptric` (``d`` and ``p`` enter through their
  ratio only).

With a ``mirror`` node, ``camera_matrix`` is the paper's ``K``: it maps the paper's
normalized catadioptric coordinates ``x_i`` (with their flipped ``y``) to pixels.

OpenCV's ``omnidir`` module (Mei's model) writes a top-level ``xi`` instead. The paper's
model is Mei's with ``xi = l``, the focal lengths scaled by ``m - l`` and ``y`` flipped
(see :class:`~foveate.control.cameras.Catadioptric`). Only ``m - l`` times the focal length
is observable, so a file with ``xi`` loads as ``l = xi``, ``m = xi + 1`` and
``K = K_omnidir · diag(1, -1, 1)`` (the skew and ``fy`` change sign; the pixel of every
point is the one ``omnidir`` computes). ``omnidir`` distortion coefficients must be zero,
since the catadioptric model has no lens distortion, unless the loader is told to ignore
them. :func:`save_camera` writes this form with ``omnidir=True``.

Every problem raises :class:`CalibrationError` naming the file and the key.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from foveate.control.cameras import CameraModel, Catadioptric, Perspective
from foveate.control.errors import FoveateError

logger = logging.getLogger(__name__)

__all__ = [
    "MIRROR_TYPES",
    "CalibrationError",
    "CameraCalibration",
    "load_calibration",
    "load_camera",
    "save_camera",
]

#: The mirror type a ``mirror`` node names -> the camera model it makes (a planar mirror
#: keeps the perspective camera).
_MIRROR_MODELS: dict[str, CameraModel] = {
    "parabolic": CameraModel.PARABOLIC,
    "hyperbolic": CameraModel.HYPERBOLIC,
    "elliptical": CameraModel.ELLIPTICAL,
    "planar": CameraModel.PERSPECTIVE,
}
_MIRROR_NAMES = {model: name for name, model in _MIRROR_MODELS.items()}
#: The mirror parameters each camera model's mirror type needs.
_MIRROR_PARAMS: dict[CameraModel, tuple[str, ...]] = {
    CameraModel.PARABOLIC: ("p",),
    CameraModel.HYPERBOLIC: ("d", "p"),
    CameraModel.ELLIPTICAL: ("d", "p"),
    CameraModel.PERSPECTIVE: (),
}

MIRROR_TYPES = tuple(_MIRROR_MODELS)
"""The mirror types of Table 3 that a ``mirror`` node may name."""

_K_KEYS = ("camera_matrix", "K")
_D_KEYS = ("distortion_coefficients", "D")
_REL_TOL = 1e-9


class CalibrationError(FoveateError, ValueError):
    """A calibration file that cannot be read: names the file and the offending key."""

    def __init__(self, path: str | os.PathLike[str], key: str | None, problem: str) -> None:
        self.path = os.fspath(path)
        self.key = key
        where = f"{self.path}: key {key!r}" if key is not None else self.path
        super().__init__(f"{where}: {problem}")


@dataclass(frozen=True)
class CameraCalibration:
    """A camera model together with the image size it was calibrated at (if stored)."""

    camera: Perspective | Catadioptric
    image_size: tuple[int, int] | None
    """``(width, height)`` in pixels, or None when the file has no image size."""


# --- reading ---------------------------------------------------------------------------


class _Reader:
    """Typed access to the nodes of an open ``cv2.FileStorage``, with errors naming keys."""

    def __init__(self, path: Path, root: Any) -> None:
        self.path = path
        self.root = root

    def error(self, key: str | None, problem: str) -> CalibrationError:
        return CalibrationError(self.path, key, problem)

    @staticmethod
    def child(node: Any, name: str) -> Any | None:
        if not node.isMap():
            return None
        sub = node.getNode(name)
        if sub is None or sub.empty() or sub.isNone():
            return None
        return sub

    def first(self, node: Any, names: tuple[str, ...], prefix: str = "") -> tuple[str, Any] | None:
        found = [(prefix + n, sub) for n in names if (sub := self.child(node, n)) is not None]
        if len(found) > 1:
            keys = " and ".join(k for k, _ in found)
            raise self.error(found[1][0], f"both {keys} are given; use one")
        return found[0] if found else None

    def real(self, node: Any, key: str) -> float:
        if node.isInt() or node.isReal():
            value = float(node.real())
        elif node.isSeq() or node.isMap():
            arr = self.matrix(node, key)
            if arr.size != 1:
                raise self.error(key, f"must be a number, got an array of shape {arr.shape}")
            value = float(arr.ravel()[0])
        else:
            raise self.error(key, "must be a number")
        if not math.isfinite(value):
            raise self.error(key, f"must be finite, got {value!r}")
        return value

    def integer(self, node: Any, key: str) -> int:
        value = self.real(node, key)
        if value != int(value) or value <= 0:
            raise self.error(key, f"must be a positive integer, got {value!r}")
        return int(value)

    def string(self, node: Any, key: str) -> str:
        if not node.isString():
            raise self.error(key, "must be a string")
        return str(node.string())

    def matrix(self, node: Any, key: str) -> np.ndarray:
        if node.isMap():
            try:
                mat = node.mat()
            except cv2.error as exc:
                raise self.error(key, "is a map but not an opencv-matrix") from exc
            if mat is None:
                raise self.error(key, "is an empty matrix")
            arr = np.asarray(mat, dtype=float)
        elif node.isSeq():
            arr = np.asarray(self._sequence(node, key), dtype=float)
        elif node.isInt() or node.isReal():
            arr = np.asarray([float(node.real())])
        else:
            raise self.error(key, "must be a matrix or a sequence of numbers")
        if not np.all(np.isfinite(arr)):
            raise self.error(key, f"has non-finite entries: {arr.tolist()!r}")
        return arr

    def _sequence(self, node: Any, key: str) -> list[Any]:
        out: list[Any] = []
        for i in range(node.size()):
            item = node.at(i)
            if item.isSeq():
                out.append(self._sequence(item, key))
            elif item.isInt() or item.isReal():
                out.append(float(item.real()))
            else:
                raise self.error(key, f"entry {i} is not a number")
        lengths = {len(x) for x in out if isinstance(x, list)}
        if lengths and (len(lengths) > 1 or any(not isinstance(x, list) for x in out)):
            raise self.error(key, "is a ragged sequence")
        return out


def _open_storage(path: Path) -> Any:
    if not path.is_file():
        raise CalibrationError(path, None, "no such calibration file")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:
        raise CalibrationError(
            path, None, f"not a readable OpenCV FileStorage file ({exc})"
        ) from exc
    if not fs.isOpened():
        raise CalibrationError(path, None, "not a readable OpenCV FileStorage file")
    return fs


def _read_K(r: _Reader) -> np.ndarray:
    found = r.first(r.root, _K_KEYS)
    if found is None:
        raise r.error(_K_KEYS[0], f"missing (the camera matrix, also accepted as {_K_KEYS[1]!r})")
    key, node = found
    K = r.matrix(node, key)
    if K.size == 9:
        K = K.reshape(3, 3)
    if K.shape != (3, 3):
        raise r.error(key, f"must be a 3x3 matrix, got shape {K.shape}")
    if K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
        raise r.error(key, f"last row must be (0, 0, 1), got {K[2].tolist()!r}")
    if K[0, 0] == 0 or K[1, 1] == 0:
        raise r.error(key, "focal lengths must be non-zero")
    if K[1, 0] != 0:
        raise r.error(key, "entry (1, 0) must be zero")
    return K


def _read_D(r: _Reader) -> tuple[str, np.ndarray] | None:
    found = r.first(r.root, _D_KEYS)
    if found is None:
        return None
    key, node = found
    D = r.matrix(node, key).ravel()
    if D.size not in (4, 5, 8, 12, 14):
        raise r.error(key, f"must hold 4, 5, 8, 12 or 14 coefficients, got {D.size}")
    return key, D


def _read_image_size(r: _Reader) -> tuple[int, int] | None:
    w = r.child(r.root, "image_width")
    h = r.child(r.root, "image_height")
    if w is None and h is None:
        return None
    if w is None:
        raise r.error("image_width", "missing (image_height is given)")
    if h is None:
        raise r.error("image_height", "missing (image_width is given)")
    return r.integer(w, "image_width"), r.integer(h, "image_height")


def _mirror_from_type(r: _Reader, node: Any, kind: CameraModel) -> tuple[float, float]:
    params = {}
    needed = _MIRROR_PARAMS[kind]
    name_of_kind = _MIRROR_NAMES[kind]
    for name in needed:
        sub = r.child(node, name)
        if sub is None:
            raise r.error(
                f"mirror.{name}", f"missing (a {name_of_kind} mirror needs {', '.join(needed)})"
            )
        params[name] = r.real(sub, f"mirror.{name}")
    try:
        if kind is CameraModel.PARABOLIC:
            cam = Catadioptric.parabolic(params["p"])
        elif kind is CameraModel.HYPERBOLIC:
            cam = Catadioptric.hyperbolic(params["d"], params["p"])
        elif kind is CameraModel.ELLIPTICAL:
            cam = Catadioptric.elliptical(params["d"], params["p"])
        else:
            cam = Catadioptric.planar()
    except ValueError as exc:
        bad = next((n for n in needed if f" {n} " in str(exc)), needed[0] if needed else "type")
        raise r.error(f"mirror.{bad}", str(exc)) from exc
    return cam.l, cam.m


def _check_type_matches(r: _Reader, kind: CameraModel, l: float, m: float) -> None:
    ok = {
        CameraModel.PARABOLIC: l == 1.0 and m > l,
        CameraModel.PERSPECTIVE: l == 0.0,
        CameraModel.HYPERBOLIC: 0.0 < l < 1.0 and m > l,
        CameraModel.ELLIPTICAL: 0.0 < l < 1.0 and m < l,
    }[kind]
    if not ok:
        raise r.error("mirror.type", f"{_MIRROR_NAMES[kind]!r} does not match l={l!r}, m={m!r}")


def _read_mirror(r: _Reader, node: Any) -> tuple[float, float]:
    if not node.isMap():
        raise r.error("mirror", "must be a map (type, p, d or l, m)")
    type_node = r.child(node, "type")
    kind = None
    if type_node is not None:
        text = r.string(type_node, "mirror.type").strip().lower()
        if text not in _MIRROR_MODELS:
            raise r.error("mirror.type", f"unknown mirror type {text!r}; known: {MIRROR_TYPES}")
        kind = _MIRROR_MODELS[text]
    l_node, m_node = r.child(node, "l"), r.child(node, "m")
    if (l_node is None) != (m_node is None):
        missing = "mirror.l" if l_node is None else "mirror.m"
        raise r.error(missing, "missing (l and m go together)")
    lm = None
    if l_node is not None and m_node is not None:
        lm = (r.real(l_node, "mirror.l"), r.real(m_node, "mirror.m"))
    has_params = any(r.child(node, n) is not None for n in ("p", "d"))
    if kind is not None and (has_params or lm is None):
        from_type = _mirror_from_type(r, node, kind)
        if lm is not None:
            for name, a, b in (("l", lm[0], from_type[0]), ("m", lm[1], from_type[1])):
                if not math.isclose(a, b, rel_tol=_REL_TOL, abs_tol=_REL_TOL):
                    raise r.error(
                        f"mirror.{name}",
                        f"{a!r} disagrees with the {_MIRROR_NAMES[kind]} mirror ({b!r})",
                    )
        return from_type
    if lm is None:
        raise r.error("mirror.type", "missing (give type with p/d, or l and m)")
    if kind is not None:
        _check_type_matches(r, kind, *lm)
    return lm


def _catadioptric(r: _Reader, l: float, m: float, K: np.ndarray, key: str) -> Catadioptric:
    try:
        return Catadioptric(l, m, K)
    except ValueError as exc:
        raise r.error(key, str(exc)) from exc


def load_calibration(
    path: str | os.PathLike[str], *, ignore_distortion: bool = False
) -> CameraCalibration:
    """Read a camera model and its image size from an OpenCV ``FileStorage`` file.

    See the module documentation for the keys. ``ignore_distortion`` lets a catadioptric
    file carry non-zero distortion coefficients (they are dropped with a warning);
    otherwise they raise, since the catadioptric model has none.

    Raises :class:`CalibrationError` (naming the file and the key) on any problem.
    """
    p = Path(path)
    fs = _open_storage(p)
    try:
        root = fs.root()
        if root is None or not root.isMap():
            raise CalibrationError(p, None, "top level must be a map of keys")
        r = _Reader(p, root)
        K = _read_K(r)
        D = _read_D(r)
        size = _read_image_size(r)
        mirror = r.child(root, "mirror")
        xi = r.child(root, "xi")
        if mirror is not None and xi is not None:
            raise r.error("xi", "both mirror and xi are given; use one")
        if mirror is None and xi is None:
            coeffs = None
            if D is not None:
                coeffs = D[1]
                if coeffs.size > 5 and np.any(coeffs[5:] != 0):
                    raise r.error(D[0], "rational, thin-prism and tilt terms are not supported")
                coeffs = coeffs[:5]
            try:
                camera = Perspective(K, coeffs)
            except ValueError as exc:
                raise r.error(_K_KEYS[0] if D is None else D[0], str(exc)) from exc
            return CameraCalibration(camera, size)
        if D is not None and np.any(D[1] != 0):
            if not ignore_distortion:
                raise r.error(
                    D[0],
                    "the catadioptric model has no lens distortion; coefficients must be zero "
                    "(or load with ignore_distortion=True)",
                )
            logger.warning("%s: ignoring distortion coefficients %s", p, D[1].tolist())
        if mirror is not None:
            l, m = _read_mirror(r, mirror)
            return CameraCalibration(_catadioptric(r, l, m, K, "mirror"), size)
        xi_value = r.real(xi, "xi")
        if not 0.0 <= xi_value <= 1.0:
            raise r.error(
                "xi", f"must be in [0, 1] for a central catadioptric camera, got {xi_value}"
            )
        K_paper = K.copy()
        K_paper[:, 1] = -K_paper[:, 1]
        K_paper[2, 1] = 0.0
        return CameraCalibration(_catadioptric(r, xi_value, xi_value + 1.0, K_paper, "xi"), size)
    finally:
        fs.release()


def load_camera(
    path: str | os.PathLike[str], *, ignore_distortion: bool = False
) -> Perspective | Catadioptric:
    """The camera model stored in an OpenCV ``FileStorage`` file (YAML or JSON).

    A :class:`Perspective` from ``camera_matrix``/``K`` and ``distortion_coefficients``/``D``;
    a :class:`Catadioptric` when the file has a ``mirror`` node or OpenCV omnidir's ``xi``.
    Raises :class:`CalibrationError` naming the file and the key.
    """
    return load_calibration(path, ignore_distortion=ignore_distortion).camera


# --- writing ---------------------------------------------------------------------------


def _mirror_type(l: float, m: float) -> CameraModel | None:
    """The camera model of the mirror with unified-model parameters ``l``, ``m`` (if any)."""
    if l == 1.0:
        return CameraModel.PARABOLIC if m > l else None
    if l == 0.0:
        return CameraModel.PERSPECTIVE
    return CameraModel.HYPERBOLIC if m > l else CameraModel.ELLIPTICAL


def save_camera(
    path: str | os.PathLike[str],
    camera: Perspective | Catadioptric,
    image_size: tuple[int, int] | None = None,
    *,
    omnidir: bool = False,
) -> None:
    """Write ``camera`` to ``path`` in the format :func:`load_camera` reads.

    The extension picks YAML (``.yaml``/``.yml``) or JSON (``.json``). ``image_size`` is
    ``(width, height)`` in pixels. A :class:`Catadioptric` is written with a ``mirror``
    node (``type``, ``l``, ``m``), or with ``omnidir=True`` in OpenCV omnidir's convention
    (``xi`` and omnidir's camera matrix; it loads back as the same pixel mapping with
    ``m = l + 1``).
    """
    p = Path(path)
    if p.suffix.lower() not in (".yaml", ".yml", ".json"):
        raise CalibrationError(p, None, "extension must be .yaml, .yml or .json")
    if image_size is not None:
        w, h = image_size
        if int(w) != w or int(h) != h or w <= 0 or h <= 0:
            raise CalibrationError(
                p, "image_width", f"image size must be positive, got {image_size}"
            )
    if omnidir and not isinstance(camera, Catadioptric):
        raise CalibrationError(p, "xi", "omnidir=True needs a Catadioptric camera")
    try:
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE)
    except (cv2.error, SystemError) as exc:
        raise CalibrationError(p, None, f"cannot write ({exc})") from exc
    if not fs.isOpened():
        raise CalibrationError(p, None, "cannot open for writing")
    try:
        if image_size is not None:
            fs.write("image_width", int(image_size[0]))
            fs.write("image_height", int(image_size[1]))
        if isinstance(camera, Perspective):
            fs.write("camera_matrix", np.asarray(camera.K, dtype=float))
            fs.write("distortion_coefficients", np.asarray(camera.dist, dtype=float).reshape(1, -1))
        elif omnidir:
            scale = camera.m - camera.l
            K_omni = np.asarray(camera.K, dtype=float).copy()
            K_omni[:, 0] *= scale
            K_omni[:, 1] *= -scale
            K_omni[2, 1] = 0.0
            fs.write("camera_matrix", K_omni)
            fs.write("distortion_coefficients", np.zeros((1, 4)))
            fs.write("xi", float(camera.l))
        else:
            fs.write("camera_matrix", np.asarray(camera.K, dtype=float))
            fs.startWriteStruct("mirror", cv2.FileNode_MAP)
            kind = _mirror_type(camera.l, camera.m)
            if kind is not None:
                fs.write("type", _MIRROR_NAMES[kind])
            fs.write("l", float(camera.l))
            fs.write("m", float(camera.m))
            fs.endWriteStruct()
    finally:
        fs.release()
    logger.debug("wrote %s calibration to %s", type(camera).__name__, p)
