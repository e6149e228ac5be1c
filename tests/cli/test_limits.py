"""Resource limits (issue 23): under ``ulimit -v`` below what numpy, scipy and pyarrow need, a command is
one line and exit 2 at once, never an OpenBLAS hang (that ignored SIGTERM), an abort or an ImportError
traceback."""

from __future__ import annotations

import subprocess
import sys

import pytest

from doa.cli.errors import MIN_ADDRESS_SPACE_MB, check_address_space

resource = pytest.importorskip("resource")


def _limit(mb: int):
    def set_limit():
        resource.setrlimit(resource.RLIMIT_AS, (mb * 2**20, resource.RLIM_INFINITY))

    return set_limit


@pytest.mark.parametrize("mb", [300, 600])
def test_a_command_under_a_small_address_space_limit_is_one_line(tmp_path, mb):
    """Before the check: 300 MB spun in OpenBLAS (SIGTERM ignored), 600 MB aborted in OpenBLAS (exit 127)."""
    args = ["estimate", "--plant", "mimo2x5", "--fault", "stuck", "--rays", "grid:4", "--no-figure",
            "--quiet", "--out", "r.parquet"]
    res = subprocess.run([sys.executable, "-m", "doa", *args], cwd=tmp_path, capture_output=True, text=True,
                         timeout=120, preexec_fn=_limit(mb))
    assert res.returncode == 2, res.stderr
    assert res.stderr == (f"doa: error: the address-space limit (ulimit -v) is {mb} MB; doa needs at "
                          f"least {MIN_ADDRESS_SPACE_MB} MB (numpy's and scipy's OpenBLAS, pyarrow and the "
                          "worker pool map it at start); raise the limit\n")
    assert not (tmp_path / "r.parquet").exists() and not (tmp_path / "r.parquet.lock").exists()


def test_the_check_passes_at_the_minimum_and_without_a_limit(capsys):
    check_address_space(MIN_ADDRESS_SPACE_MB * 2**20)
    check_address_space(-1)  # RLIM_INFINITY where it is -1
    check_address_space()  # this process: unlimited under pytest here, or above the minimum
    assert capsys.readouterr().err == ""
    with pytest.raises(SystemExit) as info:
        check_address_space(MIN_ADDRESS_SPACE_MB * 2**20 - 1)
    assert info.value.code == 2
    assert capsys.readouterr().err.startswith(f"doa: error: the address-space limit (ulimit -v) is "
                                              f"{MIN_ADDRESS_SPACE_MB - 1} MB")
