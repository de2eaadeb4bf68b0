"""The workspace-map command (report Figures 8-9) writes two PNG files."""

import pytest

from pantograph_kinematics.workspace_map import main


def test_main_writes_both_maps(tmp_path, capsys):
    out = tmp_path / "maps"
    assert main(["--bar-length", "0.1524", "--out", str(out), "--resolution", "0.003"]) == 0
    printed = capsys.readouterr().out.split()
    for name in ("workspace_cartesian.png", "workspace_joints.png"):
        f = out / name
        assert str(f) in printed
        data = f.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10000


@pytest.mark.parametrize(
    "args",
    [
        ["--bar-length", "-1"], ["--bar-length", "nan"],
        ["--theta-a-min", "50", "--theta-a-max", "10"],
    ],
)
def test_main_refuses_bad_arguments(tmp_path, args):
    with pytest.raises(SystemExit) as exc:
        main(args + ["--out", str(tmp_path)])
    assert exc.value.code == 2
