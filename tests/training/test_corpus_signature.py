"""A checkpoint recognises its corpus on another machine: exact layout, frames to a tolerance."""

import numpy as np

from training.envs.reference import ReferenceLibrary, Topology, corpus_signature, fingerprint, same_corpus
from warp_boxloco.mjcf import load_spec


def _library(seed: int, frames: int = 400, jitter: float = 0.0) -> ReferenceLibrary:
    topo = Topology.from_spec(load_spec())
    rng = np.random.default_rng(seed)
    clips = []
    for n in (frames // 2, frames - frames // 2):
        q = np.zeros((n, topo.nq), np.float64)
        q[:, :3] = rng.normal(size=(n, 3)).cumsum(0) * 0.01
        q[:, 3] = 1.0
        q[:, 7:] = rng.normal(size=(n, topo.nq - 7)) * 0.2
        clips.append(q + jitter * np.random.default_rng(99).normal(size=q.shape))
    return ReferenceLibrary.from_clips(clips, 30.0, topo, heldout_every=2)


def test_last_bit_differences_are_the_same_corpus_and_another_seed_is_not():
    lib = _library(0)
    rec = corpus_signature(lib)
    assert same_corpus(rec, lib)
    # what another CPU's numpy produces: the same frames off in their last bits (float32 of 1e-7 noise)
    near = _library(0, jitter=1e-7)
    assert fingerprint(near) != rec["fingerprint"]
    assert same_corpus(rec, near)
    assert not same_corpus(rec, _library(1))  # another seed
    assert not same_corpus(rec, _library(0, frames=430))  # another layout
    moved = _library(0, jitter=1e-2)  # a real change of the frames
    assert not same_corpus(rec, moved)


def test_an_older_checkpoint_with_only_the_exact_hash_still_matches_where_it_was_made():
    lib = _library(0)
    assert same_corpus({"fingerprint": fingerprint(lib)}, lib)
    assert not same_corpus({"fingerprint": fingerprint(lib)}, _library(0, jitter=1e-7))
