"""Textures for the indoor worlds, all cut from images that scikit-image ships.

Nothing is downloaded: every image comes from the files inside the installed
``skimage.data`` package (``astronaut``, ``brick``, ``grass``, ``lfw_subset`` ...). The
atlas is a ``(T, S, S, 3)`` uint8 array of square RGB tiles; worlds refer to a texture by
its index, found by name in :data:`TEXTURE_NAMES`.

- Surfaces: ``brick``, ``gravel``, ``grass``, ``coffee`` (coffee cups), ``stone``
  (the moon), ``paper`` (text), ``coins``, ``cells`` (immunohistochemistry), ``sky``
  (Hubble deep field), ``cat`` (chelsea), ``rocket``, ``camera``, ``retina``,
  ``checker``: walls, floors, furniture and posters.
- Faces: ``face_astronaut`` (the paper-room target) and ``face_lfw_00`` ... the first
  100 images of the Labeled Faces in the Wild subset (grey 25x25 faces, tinted to skin),
  for randomised targets.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

TILE_PX = 256
N_LFW_FACES = 40


def _skimage_data():
    try:
        import skimage.data as data
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError(
            "the indoor worlds take their textures from scikit-image's bundled images; "
            "install the project's vision extra: pip install -e '.[vision]'"
        ) from exc
    return data


def _rgb_tile(image: np.ndarray, tint: tuple[float, float, float] = (1.0, 1.0, 1.0)) -> np.ndarray:
    img = np.asarray(image)
    if img.dtype == bool:
        img = img.astype(np.uint8) * 255
    if img.dtype != np.uint8:
        img = np.clip(img * 255.0 if img.max() <= 1.0 else img, 0, 255).astype(np.uint8)
    if img.ndim == 2:
        img = np.repeat(img[:, :, None], 3, axis=2)
    img = img[:, :, :3]
    img = cv2.resize(img, (TILE_PX, TILE_PX), interpolation=cv2.INTER_AREA)
    return np.clip(img.astype(np.float32) * np.asarray(tint, np.float32), 0, 255).astype(np.uint8)


def _surfaces(data) -> dict[str, np.ndarray]:
    return {
        "brick": _rgb_tile(data.brick(), (1.0, 0.75, 0.6)),
        "gravel": _rgb_tile(data.gravel(), (0.9, 0.9, 0.85)),
        "grass": _rgb_tile(data.grass(), (0.7, 0.95, 0.6)),
        "coffee": _rgb_tile(data.coffee()[:, 200:500]),
        "stone": _rgb_tile(data.moon(), (1.0, 0.95, 0.9)),
        "paper": _rgb_tile(data.text()),
        "coins": _rgb_tile(data.coins(), (1.0, 0.9, 0.7)),
        "cells": _rgb_tile(data.immunohistochemistry()),
        "sky": _rgb_tile(data.hubble_deep_field()[:500, :500]),
        "cat": _rgb_tile(data.chelsea()[:, 75:375]),
        "rocket": _rgb_tile(data.rocket()[:, 100:527]),
        "camera": _rgb_tile(data.camera()),
        "retina": _rgb_tile(data.retina()[200:1200, 200:1200]),
        "checker": _rgb_tile(data.checkerboard()),
    }


def _faces(data) -> dict[str, np.ndarray]:
    faces = {"face_astronaut": _rgb_tile(data.astronaut()[15:190, 148:302])}
    lfw = data.lfw_subset()[:N_LFW_FACES]
    for i, face in enumerate(lfw):
        faces[f"face_lfw_{i:02d}"] = _rgb_tile(face, (1.0, 0.82, 0.68))
    return faces


@functools.cache
def texture_atlas() -> tuple[np.ndarray, tuple[str, ...]]:
    """The atlas ``(T, TILE_PX, TILE_PX, 3)`` uint8 and the name of each tile."""
    data = _skimage_data()
    tiles = {**_surfaces(data), **_faces(data)}
    # Plain tiles give shirts, trousers and skin their colour under the same lookup.
    tiles["plain"] = np.full((TILE_PX, TILE_PX, 3), 255, np.uint8)
    names = tuple(tiles)
    atlas = np.stack([tiles[n] for n in names])
    atlas.setflags(write=False)
    return atlas, names


def texture_index(name: str) -> int:
    """Index of the texture ``name`` in :func:`texture_atlas`."""
    return texture_atlas()[1].index(name)


SURFACE_NAMES = (
    "brick",
    "gravel",
    "grass",
    "coffee",
    "stone",
    "paper",
    "coins",
    "cells",
    "sky",
    "cat",
    "rocket",
    "camera",
    "retina",
    "checker",
)
