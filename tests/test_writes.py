"""The pictures and tables of preprocess/ and postprocess/ are written atomically
(preprocess/atomic.py): a write that fails half-way, as on a full disk, leaves the previous
file as it was and no temporary file beside it."""

from __future__ import annotations

import errno
from pathlib import Path

import pytest


def failing_figure():
    """A matplotlib figure whose savefig writes part of the file, then finds the disk full."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure()

    def savefig(path, **_):
        Path(path).write_bytes(b"\x89PNG partial")
        raise OSError(errno.ENOSPC, "No space left on device")

    fig.savefig = savefig
    return fig


def assert_untouched(folder: Path, good: Path, content: bytes):
    assert good.read_bytes() == content
    assert sorted(p.name for p in folder.iterdir()) == [good.name]


@pytest.mark.parametrize("module", ["postprocess.figures", "postprocess.clinical", "preprocess.plots_mesh",
                                    "preprocess.plots_dti"])
def test_a_failed_picture_keeps_the_previous_one(tmp_path, module):
    """Every module that draws saves through the one helper, which keeps the previous file."""
    import importlib

    save_figure = importlib.import_module(module).save_figure
    good = tmp_path / "picture.png"
    good.write_bytes(b"the previous picture")
    with pytest.raises(OSError) as info:
        save_figure(failing_figure(), str(good))
    assert info.value.errno == errno.ENOSPC
    assert_untouched(tmp_path, good, b"the previous picture")


def test_a_failed_table_keeps_the_previous_one(tmp_path):
    from postprocess import clinical

    good = tmp_path / "clinical.csv"
    good.write_bytes(b"time_h\n1\n")
    with pytest.raises(ValueError):
        clinical.write_csv(str(good), [("time_h", [1.0, "not a number"])])
    assert_untouched(tmp_path, good, b"time_h\n1\n")
    clinical.write_csv(str(good), [("time_h", [1.0, 2.0]), ("Vd10_mL", [0.5, 0.25])])
    assert good.read_text() == "time_h,Vd10_mL\n1,0.5\n2,0.25\n"
