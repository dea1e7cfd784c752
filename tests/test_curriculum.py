"""Curricula by hand."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxloco.tasks import curriculum


def level(lv, dist, cmd, key=0, n=10):
    return int(curriculum.terrain_level(jnp.asarray(lv), jnp.asarray(dist), jnp.asarray(cmd),
                                        20.0, 8.0, n, jax.random.PRNGKey(key)))


def test_terrain_level_up_down_stay():
    # walked 4.5 m > half a tile (4 m): up
    assert level(3, 4.5, [1.0, 0.0]) == 4
    # commanded 0.5 m/s for 20 s -> half of 10 m = 5 m; walked 4.5 m > 4 m: up wins over down
    assert level(3, 4.5, [0.5, 0.0]) == 4
    # commanded 0.3 m/s: half of 6 m = 3 m; walked 2 m: down
    assert level(3, 2.0, [0.3, 0.0]) == 2
    # walked 3.5 m: neither
    assert level(3, 3.5, [0.3, 0.0]) == 3
    # never below 0
    assert level(0, 0.0, [1.0, 0.0]) == 0


def test_terrain_level_past_the_top_goes_random():
    got = {level(9, 5.0, [1.0, 0.0], key=k) for k in range(40)}
    assert got <= set(range(10)) and len(got) > 3


def test_command_range_widens_only_on_good_tracking():
    r = jnp.array([0.0, 1.0])
    np.testing.assert_allclose(curriculum.command_range(r, jnp.array(0.9), 0.8, 0.5, 2.0),
                               [-0.5, 1.5])
    np.testing.assert_allclose(curriculum.command_range(r, jnp.array(0.7), 0.8, 0.5, 2.0),
                               [0.0, 1.0])
    np.testing.assert_allclose(curriculum.command_range(jnp.array([-1.8, 1.9]), jnp.array(1.0),
                                                        0.8, 0.5, 2.0), [-2.0, 2.0])
