"""Bad jobs (issue 17 item 6).

A clear error with line and column (or element), and nothing returned -- from files, through the
one entry point :func:`load_placed_job`.
"""

import os

import pytest

import pantograph_kinematics.job as job_module
from pantograph_kinematics.job import MAX_JOB_BYTES, JobError, decode_job_bytes
from pantograph_kinematics.job_input import load_job, load_placed_job, parse_job
from pantograph_kinematics.placement import Placement


def write(tmp_path, name, data):
    p = tmp_path / name
    p.write_bytes(data if isinstance(data, bytes) else data.encode())
    return str(p)


def refused(path, **kw):
    with pytest.raises(JobError) as exc:
        load_placed_job(path, **kw)
    return exc.value


def test_unknown_code(tmp_path):
    e = refused(write(tmp_path, "a.ngc", "G21 G90\nG1 X1 Y1 F100\n  G28\n"))
    assert (e.source.line, e.source.column) == (3, 3) and "unsupported code G28" in str(e)


def test_arc_radius_not_matching_its_end_points(tmp_path):
    e = refused(write(tmp_path, "a.nc", "G0 X10 Y0\nG1 Z-1 F300\nG2 X0 Y-10.5 I-10 J0\n"))
    assert (e.source.line, e.source.column) == (3, 14) and "not on the arc's circle" in str(e)


def test_job_leaving_the_workspace(tmp_path):
    path = write(tmp_path, "a.gcode", "G0 X150 Y150\nG1 Z-1 F1500\nG1 X160\nG1 X400\n")
    e = refused(path, placement=Placement("explicit", scale=1.0))
    assert e.source.line == 4 and e.constraint is not None and e.constraint in str(e)
    assert load_placed_job(path).job is not None  # the same job fits when scaled by "fit"


@pytest.mark.parametrize("data", [b"", b"\n\n  \t\n", b"(nothing)\n;\n", b"\xef\xbb\xbf"])
def test_empty_file(tmp_path, data):
    e = refused(write(tmp_path, "a.ngc", data))
    assert "empty job" in str(e)


def test_100_mb_file_refused_by_its_size_before_reading(tmp_path, monkeypatch):
    path = tmp_path / "huge.ngc"
    with open(path, "wb") as fh:
        fh.truncate(100_000_000)  # sparse: 100 MB by size, nothing written

    def no_open(*a, **k):
        raise AssertionError("the file was opened")

    monkeypatch.setattr(job_module, "open", no_open, raising=False)
    e = refused(str(path))
    assert "100000000 bytes" in str(e) and str(MAX_JOB_BYTES) in str(e)
    # and the limit holds for text given directly
    with pytest.raises(JobError, match="larger than the limit"):
        decode_job_bytes(b"G1 X1 F1\n" * (MAX_JOB_BYTES // 9 + 1))


@pytest.mark.parametrize("data,line,column", [
    (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", 1, 1),
    (b"G1 X1 F60\nG1 X2\nG1 X\x00\x00", 3, 5),
    (b"G1 X1 F60\n\xc3\x28 junk", 2, 1),
    (bytes(range(256)), 1, 1),
])
def test_binary_junk(tmp_path, data, line, column):
    e = refused(write(tmp_path, "a.ngc", data))
    assert "binary content" in str(e) and (e.source.line, e.source.column) == (line, column)


def test_binary_junk_as_svg_and_dxf(tmp_path):
    for name in ("a.svg", "a.dxf"):
        assert "binary content" in str(refused(write(tmp_path, name, os.urandom(64) + b"\x00")))


def test_bad_svg_and_dxf_files(tmp_path):
    e = refused(
        write(
            tmp_path, "a.svg", '<svg xmlns="http://www.w3.org/2000/svg">\n<path d="M 0 0 L 1 1"\n'
        )
    )
    assert e.source.line is not None and "not a valid SVG" in str(e)
    e = refused(write(tmp_path, "b.svg", '<svg xmlns="http://www.w3.org/2000/svg"><image '
                                         'id="photo" '
                                         'href="x.png" width="10" height="10"/></svg>'))
    assert e.source.element == "'photo'"
    e = refused(write(tmp_path, "a.dxf", "0\nSECTION\n2\nENTITIES\n0\nENDSEC\n0\nEOF\n"))
    assert "empty job" in str(e)
    e = refused(write(tmp_path, "b.dxf", "this is not a dxf\n"))
    assert "not a valid DXF" in str(e)


def test_unknown_format_and_missing_file(tmp_path):
    with pytest.raises(JobError, match="cannot tell the format"):
        load_job(write(tmp_path, "a.txt", "G1 X1 F1\n"))
    assert len(load_job(write(tmp_path, "b.txt", "G1 X1 F1\n"), format="gcode").motions) == 1
    with pytest.raises(JobError, match="unknown job format"):
        parse_job("G1 X1 F1", "hpgl")
    with pytest.raises(JobError, match="cannot read job file"):
        load_job(str(tmp_path / "missing.ngc"))
