"""Scalars and poses gathered per entity and sent as columns. A robot state alone is a hundred rows (a
position per joint, a pose per body); one ``log`` call each would cost more than the stack's own loop."""

from __future__ import annotations

import numpy as np
import rerun as rr

from view.timing import When, time_columns


class ColumnBatcher:
    def __init__(self, rec: rr.RecordingStream) -> None:
        self.rec = rec
        self._scalars: dict[tuple[str, tuple[str, ...]], tuple[list[When], list[float]]] = {}
        self._poses: dict[tuple[str, tuple[str, ...]], tuple[list[When], list[np.ndarray], list[np.ndarray]]] = {}

    def scalar(self, entity: str, when: When, value: float) -> None:
        whens, values = self._scalars.setdefault((entity, when.timelines()), ([], []))
        whens.append(when)
        values.append(float(value))

    def pose(self, entity: str, when: When, translation: np.ndarray, rotation: np.ndarray) -> None:
        """``rotation``: a 3x3 matrix, parent_R_entity."""
        whens, translations, rotations = self._poses.setdefault((entity, when.timelines()), ([], [], []))
        whens.append(when)
        translations.append(np.asarray(translation, dtype=np.float64))
        rotations.append(np.asarray(rotation, dtype=np.float64).reshape(3, 3))

    def flush(self) -> None:
        scalars, self._scalars = self._scalars, {}
        poses, self._poses = self._poses, {}
        for (entity, _), (whens, values) in scalars.items():
            self.rec.send_columns(entity, indexes=time_columns(whens),
                                  columns=rr.Scalars.columns(scalars=np.array(values, dtype=np.float64)))
        for (entity, _), (whens, translations, rotations) in poses.items():
            self.rec.send_columns(entity, indexes=time_columns(whens), columns=rr.Transform3D.columns(
                translation=np.stack(translations), mat3x3=np.stack(rotations)))
