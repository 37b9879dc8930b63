"""Perception behind sam3, ground and vqa, and deprojection, all on the trusted side.

In simulation the default segmenter and grounder are oracles: they read the renderer's segmentation
and match the prompt against the scene's object names and aliases (the brief says so). A real model
server can stand in over HTTP. vqa needs a vision model (the Anthropic API with a key configured);
without one it fails with a clear "unavailable" error, never a made-up answer.
"""

from __future__ import annotations

import base64
import os
import re

import httpx
import numpy as np

DEPTH_WINDOW = 5
MAX_DEPTH_M = 10.0  # beyond this the ray met no surface (the renderer's far plane)
ARTICLES = re.compile(r"\b(the|a|an)\b")


class PerceptionUnavailable(ValueError):
    """The call cannot be served here (reported to the program as an ApiError)."""


def deproject(frame: dict, u: float, v: float) -> np.ndarray:
    depth = frame["depth"]
    height, width = depth.shape
    col, row = int(round(u)), int(round(v))
    if not (0 <= col < width and 0 <= row < height):
        raise ValueError(f"pixel ({u}, {v}) is outside the {width}x{height} image")
    z = float(depth[row, col])
    if not 0 < z < MAX_DEPTH_M:  # a hole: fall back on the median of the valid depths around it
        half = DEPTH_WINDOW // 2
        window = depth[max(row - half, 0):row + half + 1, max(col - half, 0):col + half + 1]
        valid = window[(window > 0) & (window < MAX_DEPTH_M)]
        if not valid.size:
            raise ValueError(f"no depth at pixel ({u}, {v}): nothing within {MAX_DEPTH_M} m there")
        z = float(np.median(valid))
    K, T = frame["K"], frame["T_base_cam"]
    camera = np.array([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z, 1.0])
    return (T @ camera)[:3]


def _normalize(text: str) -> str:
    return " ".join(ARTICLES.sub(" ", text.lower()).split())


def _names(query: str, phrase: str) -> bool:
    """Whether a normalized prompt names a normalized phrase (OraclePerception._phrases says how)."""
    words, own = query.split(), phrase.split()
    if own[-len(words):] == words or words[-len(own):] == own:  # the same head noun, either more qualified
        return True
    return any(words[i:i + len(own)] == own[:-1] + [own[-1] + "'s"] for i in range(len(words) - len(own) + 1))


class OraclePerception:
    """Masks and boxes from the renderer's segmentation, by the task's object aliases."""

    def __init__(self, objects: dict[str, list[str]]):
        self.objects = {_normalize(phrase): names for phrase, names in objects.items()}

    def _phrases(self, query: str) -> list[str]:
        """The scene's phrases a prompt names: the exact one alone if there is one, otherwise every phrase
        the prompt names, the most specific (longest) first. A prompt names a phrase with the same head noun (the last word),
        one of them qualifying it further ("handle": "drawer handle"; "the red puck": "puck"), or one
        before a possessive ("the drawer's front": "drawer"). A compound whose head is another noun names
        nothing here: "door lock" is a lock, not the door; "cube" is not the "cube stand"."""
        wanted = _normalize(query)
        if wanted in self.objects:
            return [wanted]
        return sorted((p for p in self.objects if _names(wanted, p)), key=lambda p: (-len(p), p))

    def masks(self, frame: dict, query: str) -> list[dict]:
        found = []
        for phrase in self._phrases(query):
            names = set(self.objects[phrase])
            codes = [code for code, labels in frame["labels"].items() if labels & names]
            mask = np.isin(frame["segmentation"], codes)
            if mask.any():
                found.append({"label": phrase, "score": 1.0, "mask": mask})
        return found

    def boxes(self, frame: dict, query: str) -> list[dict]:
        return [{"label": m["label"], "score": 1.0, "box": _bounding_box(m["mask"])} for m in self.masks(frame, query)]

    def answer(self, frame: dict, query: str) -> str:
        raise PerceptionUnavailable("vqa is unavailable: no vision model is configured for this worker")


def _bounding_box(mask: np.ndarray) -> list[int]:
    rows, cols = np.nonzero(mask)
    return [int(cols.min()), int(rows.min()), int(cols.max()) + 1, int(rows.max()) + 1]


def _png(rgb: np.ndarray) -> bytes:
    import cv2

    ok, data = cv2.imencode(".png", rgb[..., ::-1])
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return data.tobytes()


class HttpPerception(OraclePerception):
    """A model server: POST {url}/sam3 and {url}/ground with {"query", "image_png_base64"}.

    Answers: {"results": [{"label", "score", "box"}]} for ground; the same with "mask_png_base64" for sam3.
    """

    def __init__(self, url: str, timeout: float = 30.0):
        self.url, self.timeout = url.rstrip("/"), timeout

    def _post(self, route: str, frame: dict, query: str) -> list[dict]:
        body = {"query": query, "image_png_base64": base64.b64encode(_png(frame["rgb"])).decode()}
        try:
            response = httpx.post(f"{self.url}/{route}", json=body, timeout=self.timeout)
            response.raise_for_status()
            return list(response.json()["results"])
        except (httpx.HTTPError, KeyError, ValueError) as exc:
            raise PerceptionUnavailable(f"{route} is unavailable: the model server failed ({exc})") from None

    def boxes(self, frame: dict, query: str) -> list[dict]:
        return [{"label": str(r.get("label", query)), "score": float(r.get("score", 0.0)),
                 "box": [int(x) for x in r["box"]]} for r in self._post("ground", frame, query)]

    def masks(self, frame: dict, query: str) -> list[dict]:
        import cv2

        results = []
        for r in self._post("sam3", frame, query):
            png = np.frombuffer(base64.b64decode(r["mask_png_base64"]), np.uint8)
            mask = cv2.imdecode(png, cv2.IMREAD_GRAYSCALE) > 0
            results.append({"label": str(r.get("label", query)), "score": float(r.get("score", 0.0)), "mask": mask})
        return results


class NoModelServer:
    """Where there is no renderer to read (a real rig) and no model server is configured."""

    def _unavailable(self, *_):
        raise PerceptionUnavailable("sam3 and ground are unavailable: this worker has no model server "
                                    "(ENCORE_PERCEPTION_URL) and no renderer to read")

    masks = boxes = _unavailable


class AnthropicVision:
    """vqa through the Anthropic Messages API (the key comes from the worker's environment only)."""

    def __init__(self, model: str | None = None):
        import anthropic

        self.client = anthropic.Anthropic(max_retries=3)
        self.model = model or os.environ.get("ENCORE_VQA_MODEL", "claude-sonnet-4-5")

    def answer(self, frame: dict, query: str) -> str:
        import anthropic

        image = {"type": "base64", "media_type": "image/png", "data": base64.b64encode(_png(frame["rgb"])).decode()}
        try:
            message = self.client.messages.create(
                model=self.model, max_tokens=300,
                messages=[{"role": "user", "content": [{"type": "image", "source": image},
                                                       {"type": "text", "text": query}]}],
            )
        except anthropic.APIError as exc:
            raise PerceptionUnavailable(f"vqa is unavailable: the vision model failed ({exc})") from None
        return "".join(block.text for block in message.content if block.type == "text")


class Perception:
    """What a worker serves: masks and boxes (oracle or model server), answers (vision model or none)."""

    def __init__(self, objects: dict[str, list[str]], environ=os.environ, oracle: bool = True):
        url = environ.get("ENCORE_PERCEPTION_URL")
        if url:
            self.segmenter = HttpPerception(url)
        else:
            self.segmenter = OraclePerception(objects) if oracle else NoModelServer()
        self.vision = AnthropicVision() if environ.get("ANTHROPIC_API_KEY") else None

    def masks(self, frame: dict, query: str) -> list[dict]:
        return self.segmenter.masks(frame, query)

    def boxes(self, frame: dict, query: str) -> list[dict]:
        return self.segmenter.boxes(frame, query)

    def answer(self, frame: dict, query: str) -> str:
        if self.vision is None:
            raise PerceptionUnavailable("vqa is unavailable: no vision model is configured (the worker has no "
                                        "ANTHROPIC_API_KEY)")
        return self.vision.answer(frame, query)
