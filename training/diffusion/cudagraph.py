"""Capture a tensor function once per input shape as a CUDA graph and replay it.

Generation is a few hundred small kernels per denoising step for a model of this size: on a GPU the
time goes to launching them, not to running them. A captured graph launches the whole sampler at
once. The function must be free of host synchronisation and host-to-device copies (caches it builds
on first use are built by the warm-up run before the capture).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Hashable

import torch


class GraphCache:
    """`run(key, fn, *inputs)`: `fn(*inputs)` on CUDA through a graph captured the first time `key` is seen.

    The output is a fresh tensor (a copy of the graph's static output). A key is captured on its second call
    (the first runs eagerly), so that shapes met once, as in an evaluation over trajectories of many lengths,
    do not pay for a capture. Up to `size` graphs are kept (each holds its own memory pool). A capture that
    fails warns once and leaves the cache off: eager from then on.
    """

    def __init__(self, size: int = 4, name: str = "CUDA graph") -> None:
        self.size = size
        self.name = name
        self.enabled = True
        self._graphs: dict[Hashable, tuple[torch.cuda.CUDAGraph, tuple[torch.Tensor, ...], torch.Tensor]] = {}
        self._seen: set[Hashable] = set()  # keys called once (captured on their next call)

    def run(self, key: Hashable, fn: Callable[..., torch.Tensor], *inputs: torch.Tensor) -> torch.Tensor:
        """`fn(*inputs)`, replayed from a graph where possible (inputs must be CUDA tensors)."""
        if not self.enabled:
            return fn(*inputs)
        key = (key, *((tuple(x.shape), x.dtype, str(x.device)) for x in inputs))
        if key not in self._graphs and key not in self._seen:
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
        return out.clone()
