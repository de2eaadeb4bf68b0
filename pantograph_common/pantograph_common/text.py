"""Numbers as a person reads them (pure Python, no ROS import)."""
from __future__ import annotations

__all__ = ["plain"]


def plain(value):
    """Return ``value`` with numpy scalars and arrays as plain Python numbers and lists.

    Also inside lists and tuples, for text a person reads: ``[0.1, 0.1]``, not ``[np.float64(0.1),
    ...]`` (numpy 2's repr), in service replies, refusals and log lines.
    """
    if hasattr(value, "tolist"):  # numpy arrays and scalars
        return value.tolist()
    # also array.array (message fields)
    if isinstance(value, (list, tuple)) or type(value).__name__ == "array":
        return [plain(v) for v in value]
    return value
