"""results/wallclock.py: a run's training seconds from its CSV logs, over old- and new-style resumes."""
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, 'results'))
import wallclock  # noqa: E402


def _rows(*pairs):
    return [{'step': str(s), 'wall_s': str(w)} for s, w in pairs]


def test_old_style_restarts_are_summed_and_new_style_resumes_continue_one_series():
    # old style: the second process restarts wall_s at 0 and repeats steps 240-260 (interrupted at 260,
    # resumed from 240); then a new-style resume from 400 continues the series (rows past it dropped)
    rows = _rows((100, 50), (200, 100), (260, 130), (250, 5), (300, 30), (400, 80), (450, 105), (500, 130))
    assert wallclock.processes(rows) == [(100, 260, 130.0), (250, 500, 130.0)]
    assert wallclock.seconds_to(rows, 300) == 130 + 30
    assert wallclock.seconds_to(rows, 200) == 100
    assert wallclock.seconds_to(rows, 501) is None


def test_rows_without_a_step_or_wall_are_skipped(tmp_path):
    (tmp_path / 'episodes.csv').write_text('step,return,length,wall_s\n10,1.0,10,1.5\n,,,\n20,2.0,10,3.0\n')
    rows = wallclock.read_rows(str(tmp_path))
    assert wallclock.processes(rows) == [(10.0, 20.0, 3.0)]
