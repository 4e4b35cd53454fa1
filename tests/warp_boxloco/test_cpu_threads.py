"""The per-world CPU step split over threads (SimOptions.cpu_threads): a partition of the worlds, and the same
bits as one thread."""

import numpy as np
import pytest

import warp_boxloco as wb
from warp_boxloco.bench import contact_scene_xml
from warp_boxloco.physics import world_chunks


@pytest.mark.parametrize("nworld,nthread", [(64, 2), (33, 2), (100, 3), (7, 3), (2, 4), (1, 2)])
def test_world_chunks_partition_the_worlds(nworld, nthread):
    chunks = world_chunks(nworld, nthread)
    assert len(chunks) == min(nworld, nthread)
    starts = [a for a, _ in chunks]
    assert starts[0] == 0 and all(n > 0 for _, n in chunks)
    assert [a + n for a, n in chunks[:-1]] == starts[1:] and sum(n for _, n in chunks) == nworld
    if nworld >= 16 * nthread:  # edges on 16-world granules: no cache line shared by two threads
        assert all(a % 16 == 0 for a in starts)


def test_threaded_step_matches_one_thread_bit_for_bit(tmp_path):
    path = tmp_path / "scene.xml"
    path.write_text(contact_scene_xml())
    nworld = 35  # chunks of 16 / 19 worlds at 2 threads, 11 / 12 at 3
    out = []
    for threads in (1, 2, 3):
        model = wb.load_model(path, nworld=nworld, device="cpu", options=wb.SimOptions(cpu_threads=threads))
        assert model.cpu_threads == threads
        state, control = model.state(), model.control()
        q = np.tile(model.spec.qpos0, (nworld, 1))
        q[:, 2] += 0.02 + 0.05 * np.random.default_rng(3).random(nworld)  # every world its own drop
        state.qpos.assign(q.astype(np.float32))
        wb.step(model, state, control, nstep=12)
        out.append((state.qpos.numpy(), state.qvel.numpy(), state.flags.numpy(), state.ncon.numpy()))
    for other in out[1:]:
        for a, b in zip(out[0], other, strict=True):
            assert np.array_equal(a, b)
    assert out[0][3].min() > 0  # the boxes and feet are in contact: the solve ran in every world


def test_cpu_threads_must_be_positive():
    with pytest.raises(ValueError, match="cpu_threads"):
        wb.load_model(nworld=2, device="cpu", options=wb.SimOptions(cpu_threads=0))


def _step_in_child(model, state, control, queue):
    wb.step(model, state, control, nstep=3)
    queue.put(state.qpos.numpy())


@pytest.mark.skipif(not hasattr(__import__("os"), "fork"), reason="needs fork")
def test_threaded_step_runs_in_a_forked_child():
    """A child forked after the thread pool exists (a fork-based data loader, say) steps with pools of its own,
    rather than waiting on the parent's threads, which it does not have."""
    import multiprocessing as mp

    model = wb.load_model(nworld=4, device="cpu", options=wb.SimOptions(cpu_threads=2))
    state, control = model.state(), model.control()
    wb.step(model, state, control, nstep=2)  # the parent's pool is made here
    ctx = mp.get_context("fork")
    queue = ctx.Queue()
    child = ctx.Process(target=_step_in_child, args=(model, state, control, queue), daemon=True)
    child.start()
    got = queue.get(timeout=60)  # without pools of its own the child waits forever
    child.join(timeout=60)
    wb.step(model, state, control, nstep=3)
    assert child.exitcode == 0 and np.array_equal(got, state.qpos.numpy())
