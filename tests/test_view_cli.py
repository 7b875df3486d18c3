"""raf-view's command line: which recordings it finds, and what it says without a display."""

from pathlib import Path

import pytest

from raf.view import find_recordings, index_page, main


def fake_multirun(root: Path) -> Path:
    sweep = root / "sweep"
    for name in ("10_no_recoupling_draft", "0_none_draft", "2_no_static_mesh_draft"):
        (sweep / name).mkdir(parents=True)
        (sweep / name / "recording.rrd").write_bytes(b"x")
    (sweep / "multirun.yaml").write_text("")
    return sweep


def test_multirun_directory_expands_in_job_order(tmp_path):
    recs = find_recordings([fake_multirun(tmp_path)])
    assert [r.parent.name for r in recs] == ["0_none_draft", "2_no_static_mesh_draft", "10_no_recoupling_draft"]


def test_run_dirs_and_files_are_taken_as_given(tmp_path):
    sweep = fake_multirun(tmp_path)
    a, b = sweep / "2_no_static_mesh_draft", sweep / "0_none_draft" / "recording.rrd"
    assert find_recordings([a, b]) == [a / "recording.rrd", b]


def test_a_directory_without_recordings_is_a_clear_error(tmp_path):
    with pytest.raises(SystemExit, match="holds no recording.rrd"):
        find_recordings([tmp_path])


def test_index_page_has_one_viewer_per_run(tmp_path):
    recs = find_recordings([fake_multirun(tmp_path)])
    page = index_page(recs, 9090, 9095)
    assert page.count("<iframe") == 3 and "0_none_draft" in page and "location.hostname" in page


def test_native_viewer_without_display_points_to_web(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main([str(fake_multirun(tmp_path))]) == 2
    assert "--web" in capsys.readouterr().err
