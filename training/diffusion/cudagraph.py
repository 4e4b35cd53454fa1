"""Capture a tensor function once per input shape as a CUDA graph and replay it.

Generation is a few hundred small kernels per denoising step for a model of this size: on a GPU the
time goes to launching them, not to running them. A captured graph launches the whole sampler at
once. The function must be free of host synchronisation and host-to-device copies (caches it builds
on first use are built by the warm-up run before the capture).
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable, Hashable
from typing import Any

import torch


def _clone(out: Any) -> Any:
    """A copy of a graph's static output: a tensor, or a tuple or dataclass of tensors."""
    if isinstance(out, torch.Tensor):
        return out.clone()
    if dataclasses.is_dataclass(out):
        return type(out)(*(_clone(getattr(out, f.name)) for f in dataclasses.fields(out)))
    return type(out)(_clone(x) for x in out)


class GraphCache:
    """`run(key, fn, *inputs)`: `fn(*inputs)` on CUDA through a graph captured per key and input shapes.

    The output is a fresh copy of the graph's static output (a tensor, or a tuple or dataclass of them). With
    `eager_first`, a key is captured on its second call (the first runs eagerly), so that shapes met once, as
    in an evaluation over trajectories of many lengths, do not pay for a capture; otherwise on its first.
    Up to `size` graphs are kept (each holds its own memory pool). A capture that fails warns once and leaves
    the cache off: eager from then on.
    """

    def __init__(self, size: int = 4, name: str = "CUDA graph", eager_first: bool = True) -> None:
        self.size = size
        self.name = name
        self.eager_first = eager_first
        self.enabled = True
        self._graphs: dict[Hashable, tuple[torch.cuda.CUDAGraph, tuple[torch.Tensor, ...], Any]] = {}
        self._seen: set[Hashable] = set()  # keys called once (captured on their next call)

    def run(self, key: Hashable, fn: Callable[..., Any], *inputs: torch.Tensor) -> Any:
        """`fn(*inputs)`, replayed from a graph where possible (inputs must be CUDA tensors)."""
        if not self.enabled:
            return fn(*inputs)
        key = (key, *((tuple(x.shape), x.dtype, str(x.device)) for x in inputs))
        if self.eager_first and key not in self._graphs and key not in self._seen:
            if len(self._seen) > 256:
                self._seen.clear()
            self._seen.add(key)
            return fn(*inputs)
        if key not in self._graphs:
            static = tuple(x.detach().clone() for x in inputs)
            try:
                with torch.cuda.device(inputs[0].device):
                    side = torch.cuda.Stream()
                    side.wait_stream(torch.cuda.current_stream())
                    with torch.cuda.stream(side):  # warm-up outside the capture: caches, library handles
                        fn(*static)
                    torch.cuda.current_stream().wait_stream(side)
                    graph = torch.cuda.CUDAGraph()
                    with torch.cuda.graph(graph):
                        out = fn(*static)
            except RuntimeError as exc:  # a capture-unsafe op: run eagerly from now on
                warnings.warn(f"{self.name} capture failed, running eagerly: {exc}", stacklevel=3)
                self.enabled = False
                return fn(*inputs)
            if len(self._graphs) >= self.size:
                self._graphs.pop(next(iter(self._graphs)))
            self._graphs[key] = (graph, static, out)
        graph, static, out = self._graphs[key]
        for dst, src in zip(static, inputs, strict=True):
            dst.copy_(src)
        graph.replay()
        return _clone(out)
