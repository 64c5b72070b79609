"""Orbax checkpoints: round trip, keep-last-k plus best, and restores after interrupted saves."""

import shutil

import jax
import jax.numpy as jnp
import numpy as np

from mamv2xcalib_jax.checkpoints import RunCheckpoints


def make_state(value: float):
    return {"params": {"w": jnp.full((3, 2), float(value)), "b": jnp.arange(2.0) + value}, "step": jnp.asarray(int(value))}


def test_round_trip_keep_last_and_best(tmp_path):
    checkpoints = RunCheckpoints(tmp_path, keep=2)
    for step in (1, 2, 3):
        checkpoints.save(step, make_state(step), {"data_step": step})
    assert checkpoints.save_best(2, make_state(2), {"data_step": 2}, val_error=1.5)
    assert not checkpoints.save_best(3, make_state(3), {"data_step": 3}, val_error=2.0)
    checkpoints.wait()
    assert sorted(checkpoints.last.all_steps()) == [2, 3]
    abstract = jax.eval_shape(lambda: make_state(0.0))
    state, record, step = checkpoints.restore(abstract)
    assert step == 3 and record["data_step"] == 3
    np.testing.assert_array_equal(np.asarray(state["params"]["w"]), np.full((3, 2), 3.0))
    state, record, step = checkpoints.restore(abstract, which="best")
    assert step == 2 and float(state["params"]["b"][0]) == 2.0
    checkpoints.close()


def test_an_interrupted_save_is_never_restored(tmp_path):
    checkpoints = RunCheckpoints(tmp_path, keep=3)
    checkpoints.save(1, make_state(1), {"data_step": 1})
    checkpoints.save(2, make_state(2), {"data_step": 2})
    checkpoints.close()
    last = tmp_path / "last"
    # A kill during a save leaves Orbax's temporary folder behind: it must be ignored.
    shutil.copytree(last / "2", last / "3.orbax-checkpoint-tmp-1234")
    # A committed step whose files were damaged afterwards must fail cleanly and fall back.
    for item in (last / "2" / "state").iterdir():
        if item.is_file():
            item.write_bytes(b"garbage")
        else:
            shutil.rmtree(item)
    reopened = RunCheckpoints(tmp_path, keep=3)
    state, record, step = reopened.restore(jax.eval_shape(lambda: make_state(0.0)))
    assert step == 1 and record["data_step"] == 1
    np.testing.assert_array_equal(np.asarray(state["params"]["w"]), np.full((3, 2), 1.0))
    reopened.close()


def test_no_checkpoint_gives_none(tmp_path):
    checkpoints = RunCheckpoints(tmp_path)
    assert checkpoints.restore(None) is None and checkpoints.record() is None
    checkpoints.close()
