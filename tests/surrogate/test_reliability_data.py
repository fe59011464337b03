"""Training data: chunks checked against a schema and the folder's plan; generate never deletes.

Every malformed chunk, plan and folder is made here from a small generated set (the analytic
stand-in physics). Each case asserts one line naming the file (and the chunk's own row and the
field where there is one), and that nothing stored changed.
"""

import shutil

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from physics.errors import InputError
from surrogate.atomic import locked
from surrogate.cli import main
from surrogate.doe import ID_COLUMN, sobol_plan, write_plan
from surrogate.generate import generate, load_failures, load_training_data
from tests.surrogate.analytic import POISON_FRICTION, analytic_tgamma, constant_balance


def _plan(n=40, seed=3, poison=(13,)):
    plan = sobol_plan(n, seed=seed, coupler_balance=constant_balance)
    plan.loc[list(poison), "friction_coefficient"] = POISON_FRICTION
    return plan


def _other_physics(conditions):
    return analytic_tgamma(conditions) * 1.01


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    """A generated folder: 40 conditions in 4 chunks of 10, condition 13 failed."""
    out = tmp_path_factory.mktemp("stored") / "set"
    report = generate(plan=_plan(), out_dir=out, chunk_size=10, n_jobs=1,
                      physics=analytic_tgamma)
    assert report["n_ok"] == 39 and report["n_failed"] == 1
    return out


def _snapshot(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def _copy(stored, tmp_path):
    folder = tmp_path / "set"
    shutil.copytree(stored, folder)
    return folder


def _rewrite(path, edit):
    """Rewrite a chunk with ``edit(frame) -> frame``, keeping its Parquet metadata."""
    table = pq.read_table(path)
    frame = edit(table.to_pandas())
    new = pa.Table.from_pandas(frame, preserve_index=False)
    pq.write_table(new.replace_schema_metadata(table.schema.metadata), path)


def _set(column, row, value):
    def edit(frame):
        frame = frame.copy()
        frame.loc[row - 1, column] = value
        return frame
    return edit


def _refused(folder, *fragments):
    """load_training_data and `railtwin train` refuse ``folder`` in one line; nothing changes."""
    before = _snapshot(folder)
    with pytest.raises(InputError) as info:
        load_training_data(folder)
    message = str(info.value)
    assert "\n" not in message
    for fragment in fragments:
        assert fragment in message, message
    assert _snapshot(folder) == before  # and no lock file is left beside it
    assert not list(folder.parent.glob(".*.lock"))
    return message


def test_the_stored_set_loads(stored):
    data = load_training_data(stored)
    assert len(data) == 39 and data[ID_COLUMN].is_unique
    assert list(load_failures(stored)[ID_COLUMN]) == [13]


@pytest.mark.parametrize("damage, fragments", [
    (lambda p: p.write_bytes(p.read_bytes()[:300]), ["chunk_00001.parquet",
                                                     "is not a readable Parquet file"]),
    (lambda p: p.write_bytes(b""), ["chunk_00001.parquet", "is not a readable Parquet file"]),
    (lambda p: p.write_text("condition_id,speed_m_s\n1,2\n"),
     ["chunk_00001.parquet", "is not a readable Parquet file"]),
    (lambda p: _rewrite(p, lambda f: f.drop(columns=ID_COLUMN)),
     ["chunk_00001.parquet: field 'condition_id': missing column"]),
    (lambda p: _rewrite(p, lambda f: f.drop(columns="tgamma_23l")),
     ["chunk_00001.parquet: field 'tgamma_23l': missing column"]),
    (lambda p: _rewrite(p, _set("speed_m_s", 3, np.nan)),
     ["chunk_00001.parquet: row 3: field 'speed_m_s'"]),
    (lambda p: _rewrite(p, _set("tgamma_12r", 2, np.inf)),
     ["chunk_00001.parquet: row 2: field 'tgamma_12r': must be a finite"]),
    (lambda p: _rewrite(p, _set("tgamma_11l", 7, np.nan)),
     ["chunk_00001.parquet: row 7: field 'tgamma_11l'"]),
    (lambda p: _rewrite(p, _set("notch", 5, 12)),
     ["chunk_00001.parquet: row 5: field 'notch'"]),
    (lambda p: _rewrite(p, lambda f: f.assign(notch=f["notch"].astype(str))),
     ["chunk_00001.parquet: field 'notch': must be numeric"]),
    (lambda p: _rewrite(p, _set(ID_COLUMN, 4, 11)),  # 11 is row 2's id
     ["chunk_00001.parquet: row 4: field 'condition_id': repeats condition_id 11"]),
    (lambda p: _rewrite(p, _set(ID_COLUMN, 4, 25)),  # an id of chunk 2: duplicate across
     ["chunk_00001.parquet: row 4: field 'condition_id': condition_id 25 is not one of"]),
    (lambda p: _rewrite(p, _set("speed_m_s", 6, 1.0)),
     ["chunk_00001.parquet: row 6: field 'speed_m_s': differs from the plan"]),
    (lambda p: _rewrite(p, lambda f: f.iloc[1:]),
     ["chunk_00001.parquet: field 'condition_id': has no row for condition_id(s) [10]"]),
    (lambda p: p.unlink(), ["is incomplete: 1 of 4 chunks missing (first: chunk_00001"]),
    (lambda p: shutil.copy(p, p.with_name("chunk_00001 (copy).parquet")),
     ["chunk_00001 (copy).parquet: is not one of the 4 chunks"]),
    (lambda p: p.with_name("failed_00001.parquet").write_bytes(b"PAR1"),
     ["failed_00001.parquet: is not a readable Parquet file"]),
    (lambda p: (p.parent / "plan.parquet").unlink(), ["has no plan.parquet"]),
])
def test_damaged_chunk_is_refused_naming_file_row_and_field(stored, tmp_path, damage,
                                                             fragments):
    folder = _copy(stored, tmp_path)
    damage(folder / "chunk_00001.parquet")
    _refused(folder, *fragments)


def test_the_failure_record_is_checked_too(stored, tmp_path):
    folder = _copy(stored, tmp_path)
    # condition 13 is recorded as failed; a good row for it too is a contradiction
    _rewrite(folder / "failed_00001.parquet", _set(ID_COLUMN, 1, 14))
    _refused(folder, "failed_00001.parquet: row 1: field 'condition_id': condition_id 14 is "
                     "also in chunk_00001.parquet")


def test_a_folder_mixing_two_runs_is_refused(stored, tmp_path):
    # a chunk of another plan, and a chunk of the same plan computed with another physics
    other_plan = tmp_path / "other_plan"
    generate(plan=_plan(seed=9), out_dir=other_plan, chunk_size=10, n_jobs=1,
             physics=analytic_tgamma)
    other_physics = tmp_path / "other_physics"
    generate(plan=_plan(), out_dir=other_physics, chunk_size=10, n_jobs=1,
             physics=_other_physics)
    folder = _copy(stored, tmp_path)
    shutil.copy(other_plan / "chunk_00002.parquet", folder / "chunk_00002.parquet")
    _refused(folder, "chunk_00002.parquet: was computed for other conditions than rows 21 to 30",
             "mixes two runs")
    shutil.copy(stored / "chunk_00002.parquet", folder / "chunk_00002.parquet")
    shutil.copy(other_physics / "chunk_00003.parquet", folder / "chunk_00003.parquet")
    _refused(folder, "chunk_00003.parquet: was computed with physics", "mixes two runs")


def test_train_cli_prints_one_line_and_exit_2(stored, tmp_path, capsys):
    folder = _copy(stored, tmp_path)
    _rewrite(folder / "chunk_00002.parquet", _set("cant_m", 4, -0.5))
    code = main(["train", "--data", str(folder), "--out", str(tmp_path / "m"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert "chunk_00002.parquet: row 4: field 'cant_m'" in err
    assert not (tmp_path / "m.pt").exists()


def test_reading_is_refused_while_generate_writes(stored, tmp_path):
    with locked(stored, what="training-data folder"):  # what a running generate holds
        with pytest.raises(InputError, match="is being written by another railtwin process "
                                             r"\(pid \d+\)"):
            load_training_data(stored)
    load_training_data(stored)


# -- generate never deletes stored data ---------------------------------------------------

def test_empty_plan_is_refused_and_nothing_changes(stored, tmp_path, capsys):
    folder = _copy(stored, tmp_path)
    before = _snapshot(folder)
    plan = tmp_path / "empty.csv"
    plan.write_text("condition_id,speed_m_s,notch,curvature_1_m,cant_m\n")
    with pytest.raises(InputError, match="empty.csv: has no conditions"):
        generate(plan=plan, out_dir=folder, chunk_size=10, n_jobs=1, physics=analytic_tgamma)
    with pytest.raises(InputError, match="has no conditions"):
        generate(plan=_plan().iloc[:0], out_dir=folder, n_jobs=1, physics=analytic_tgamma,
                 replace=True)
    code = main(["generate", "--plan", str(plan), "--out", str(folder), "--quiet",
                 "--replace"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "empty.csv: has no conditions" in err
    assert _snapshot(folder) == before


@pytest.mark.parametrize("change", ["plan", "chunk_size", "physics"])
def test_another_set_is_refused_without_replace(stored, tmp_path, change):
    folder = _copy(stored, tmp_path)
    before = _snapshot(folder)
    kwargs = dict(plan=_plan(), out_dir=folder, chunk_size=10, n_jobs=1,
                  physics=analytic_tgamma)
    if change == "plan":
        kwargs["plan"] = _plan(30)  # a smaller plan: its run used to delete chunks 3 and 4
    elif change == "chunk_size":
        kwargs["chunk_size"] = 20
    else:
        kwargs["physics"] = _other_physics
    with pytest.raises(InputError) as info:
        generate(**kwargs)
    message = str(info.value)
    assert "\n" not in message and "holds another training set" in message
    assert "--replace" in message and "nothing was changed" in message
    assert _snapshot(folder) == before
    assert not list(tmp_path.glob("set.*"))  # no staging folder either
    # with replace, the new set takes its place in one swap
    report = generate(**kwargs, replace=True)
    assert report["replaced"]
    assert sorted(tmp_path.iterdir()) == [tmp_path / "set"]
    data = load_training_data(folder)
    assert len(data) + report["n_failed"] == len(kwargs["plan"])


def test_the_cli_refuses_another_plan_in_one_line(stored, tmp_path, capsys):
    folder = _copy(stored, tmp_path)
    before = _snapshot(folder)
    plan = write_plan(_plan(20, seed=5), tmp_path / "other.csv")
    code = main(["generate", "--plan", str(plan), "--out", str(folder), "--quiet",
                 "--jobs", "1"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert "holds another training set" in err and "--replace" in err
    assert _snapshot(folder) == before


def test_a_folder_with_other_files_is_refused_even_with_replace(tmp_path):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "notes.txt").write_text("my notes")
    for replace in (False, True):
        with pytest.raises(InputError, match="holds 1 file.* railtwin generate did not write "
                                             r"\(first: 'notes.txt'\)"):
            generate(plan=_plan(10, poison=()), out_dir=folder, chunk_size=5, n_jobs=1,
                     physics=analytic_tgamma, replace=replace)
    assert [p.name for p in folder.iterdir()] == ["notes.txt"]


def test_a_second_run_is_refused_while_the_folder_is_locked(stored, tmp_path):
    folder = _copy(stored, tmp_path)
    before = _snapshot(folder)
    with locked(folder, what="training-data folder"):
        with pytest.raises(InputError, match=r"set: training-data folder is in use by another "
                                             r"railtwin process \(pid \d+\)"):
            generate(plan=_plan(30), out_dir=folder, chunk_size=10, n_jobs=1,
                     physics=analytic_tgamma, replace=True)
    assert _snapshot(folder) == before


def test_replacement_reuses_unchanged_chunks_and_resumes(stored, tmp_path):
    folder = _copy(stored, tmp_path)
    plan = _plan()
    plan.loc[25, "speed_m_s"] = 2.0  # only chunk 2 changes
    report = generate(plan=plan, out_dir=folder, chunk_size=10, n_jobs=1,
                      physics=analytic_tgamma, replace=True)
    assert report["n_chunks_skipped"] == 3 and report["n_computed"] == 10
    data = load_training_data(folder)
    assert data.loc[data[ID_COLUMN] == 25, "speed_m_s"].item() == 2.0
    pd.testing.assert_frame_equal(
        data[data[ID_COLUMN] < 20], load_training_data(stored)[lambda d: d[ID_COLUMN] < 20])


def test_an_unwritable_output_folder_is_one_line(tmp_path):
    (tmp_path / "file").write_text("not a folder")
    with pytest.raises(InputError, match=r"file: cannot be written \("):
        generate(plan=_plan(10, poison=()), out_dir=tmp_path / "file" / "set", n_jobs=1,
                 physics=analytic_tgamma)
    with pytest.raises(InputError, match="file: is a file, not a folder"):
        generate(plan=_plan(10, poison=()), out_dir=tmp_path / "file", n_jobs=1,
                 physics=analytic_tgamma)
