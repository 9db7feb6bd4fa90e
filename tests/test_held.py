"""The "held" metric: every target near some agent's confirmed track, against a loop."""

import jax.numpy as jnp
import numpy as np

from jaxmtt.metrics.held import all_held, targets_held


def _loop(track_pos, track_ok, target_pos, target_exists, radius):
    held = np.zeros(target_pos.shape[0], bool)
    for k in range(target_pos.shape[0]):
        if not target_exists[k]:
            continue
        for i in range(track_pos.shape[0]):
            for t in range(track_pos.shape[1]):
                d = np.hypot(*(track_pos[i, t] - target_pos[k]))
                held[k] |= bool(track_ok[i, t]) and d <= radius
    return held


def test_targets_held_matches_loop_with_batch_axes():
    rng = np.random.default_rng(0)
    E, n, T, K = 5, 3, 4, 6
    tracks = rng.uniform(0, 40, size=(E, n, T, 2))
    ok = rng.uniform(size=(E, n, T)) < 0.6
    targets = rng.uniform(0, 40, size=(E, K, 2))
    exists = rng.uniform(size=(E, K)) < 0.8
    tracks[0, 1, 2] = targets[0, 0] + (6.0, 8.0)  # exactly 10 m: held (boundary included)
    ok[0, 1, 2], exists[0, 0] = True, True
    got = np.asarray(targets_held(jnp.asarray(tracks), ok, jnp.asarray(targets), exists))
    for e in range(E):
        np.testing.assert_array_equal(got[e], _loop(tracks[e], ok[e], targets[e], exists[e], 10))
    assert got[0, 0]
    everyone = np.asarray(all_held(jnp.asarray(tracks), ok, jnp.asarray(targets), exists))
    np.testing.assert_array_equal(everyone, np.all(got | ~exists, axis=-1))
    # an invalid track never holds; a target that does not exist never blocks "all held"
    assert not np.asarray(targets_held(tracks[:1], ~ok[:1] & False, targets[:1], exists[:1])).any()
    assert np.asarray(all_held(tracks[:1], ok[:1], targets[:1], np.zeros((1, K), bool)))[0]
