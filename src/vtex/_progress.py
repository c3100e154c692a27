"""Progress bars over the named stages of a long step (tqdm's, on stderr, gone when done, as
the render's and the voxelizer's bars are), or nothing when not asked for."""

from __future__ import annotations


class Stages:
    """A bar of ``len(names)`` stages, the current one's name shown beside it: :meth:`next`
    counts the stage before done and names the new one, :meth:`close` counts the last.

    Examples
    --------
    >>> from vtex._progress import Stages
    >>> bar = Stages("texel", ["sample", "octree"], enabled=False)  # nothing shown
    >>> bar.next("sample"); bar.next("octree"); bar.close()
    """

    def __init__(self, desc: str, names, enabled: bool):
        self._bar, self._open = None, False
        if enabled:
            from tqdm import tqdm
            self._bar = tqdm(total=len(names), desc=desc, unit="stage", leave=False)

    def next(self, name: str) -> None:
        if self._bar is None:
            return
        if self._open:
            self._bar.update(1)
        self._bar.set_postfix_str(name)
        self._open = True

    def close(self) -> None:
        if self._bar is not None:
            if self._open:
                self._bar.update(1)
            self._bar.close()


class _Silent:
    """What :func:`counter` gives when not asked for a bar: counts nothing, shows nothing."""

    def update(self, n: int = 1) -> None:
        pass

    def set_postfix_str(self, text: str) -> None:
        pass

    def close(self) -> None:
        pass


def counter(total: int, desc: str, unit: str, enabled: bool):
    """A bar counting `total` `unit`s (tqdm's, on stderr, gone when done), or a silent stand-in
    with the same ``update``/``set_postfix_str``/``close``.

    Examples
    --------
    >>> from vtex._progress import counter
    >>> bar = counter(3, "cells", "cell", enabled=False)
    >>> bar.update(3); bar.close()
    """
    if not enabled:
        return _Silent()
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, leave=False)
