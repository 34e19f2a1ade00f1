"""A third shadow method, written the way a new technique is added: this one module, plus its
line in cvcts_eval.methods.REGISTRY (the tests add it with monkeypatch). It shadows nothing: every
pixel lit, so its error equals the reference's shadowed area."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NAME = "toy"
LABEL = "Unshadowed"
SECTION = "toy"


@dataclass(frozen=True)
class ToySettings:
    brightness: float = 1.0


def parse_settings(reader) -> ToySettings:
    value = reader.number("brightness", 1.0, minimum=0.0, maximum=1.0)
    reader.finish()
    return ToySettings(value)


def applies(scene) -> tuple[bool, str]:
    return True, ""


def theoretical_memory_bytes(config) -> int:
    return 0


class Method:
    passes = ("nothing",)

    def __init__(self, ctx, scene, geometry, origin):
        self.ctx, self.scene = ctx, scene
        self.info = {}
        self.gbuffer = None

    def prepare(self, camera_position=None) -> None:
        pass

    def run_before_gbuffer(self, timer) -> None:
        pass

    def run_after_gbuffer(self, timer, gbuffer) -> None:
        with timer.measure("nothing"):
            self.gbuffer = gbuffer   # reads what the frame hands it, nothing else

    def read(self) -> dict:
        g = self.gbuffer.read(np.zeros(3))
        covered = g["covered"]
        shadow = np.where(covered, 0.0, np.nan).astype(np.float32)
        level = round(255 * self.scene.config.toy.brightness)
        image = np.where(covered[..., None], g["albedo"], 0).astype(np.uint8)
        image = (image.astype(np.uint16) * level // 255).astype(np.uint8)
        return {"shadow": shadow, "image": image,
                "cascade_index": np.where(covered, 0, -1).astype(np.int8)}

    def memory(self) -> dict:
        return {"total_bytes_theoretical": 0, "allocated_texel_bytes": 0,
                "driver_reported_bytes": None}

    def record_extras(self) -> dict:
        return {}

    def cascade_summaries(self) -> list:
        return []

    def writers(self, buffers: dict) -> dict:
        return {}

    def release(self) -> None:
        pass
