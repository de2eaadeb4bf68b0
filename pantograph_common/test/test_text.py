"""Numbers in text a person reads (issue 4): plain floats, never numpy reprs."""
import array

import numpy as np

from pantograph_common.text import plain


def test_numpy_values_read_as_plain_numbers():
    assert f"{plain([np.float64(0.1), np.float64(0.1)])}" == "[0.1, 0.1]"
    assert f"{plain(np.array([0.1, -0.2]))}" == "[0.1, -0.2]"
    assert f"{plain((np.float32(0.5), 2))}" == "[0.5, 2]"
    assert f"{plain(array.array('d', [0.1, 0.2]))}" == "[0.1, 0.2]"  # a message's float64[] field
    assert plain(np.int64(3)) == 3 and type(plain(np.int64(3))) is int
    assert "np." not in f"{plain([[np.float64(1.0)], np.arange(2)])}"
