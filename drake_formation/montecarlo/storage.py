"""A study's folder: study.yaml (what it runs, for --resume) and its
results, one Parquet file per finished batch, written atomically."""

import dataclasses
import math
import os

from drake_formation.io import atomic_write, write_text
from drake_formation.montecarlo.sampling import METRICS, Study, StudyError
from drake_formation.scenario import GAIN_DRAWS, PER_ROBOT_DRAWS


def row_schema(n: int):
    import pyarrow as pa

    floats = pa.list_(pa.float64())
    fields = [
        ("variant", pa.string()),
        ("sample", pa.int64()),
        ("seed", pa.int64()),
        ("status", pa.string()),
        ("error", pa.string()),
        *(
            (f"drawn_{k}", floats)
            for k in (*PER_ROBOT_DRAWS, "initial_position_offset")
        ),
        *((f"drawn_{k}", pa.float64()) for k in GAIN_DRAWS),
        *((k, pa.float64()) for k in METRICS),
        ("theorem1_margin", pa.float64()),
        ("converged", pa.bool_()),
        ("wall_time", pa.float64()),
    ]
    return pa.schema(fields)


def write_rows(folder: str, rows: list, schema) -> None:
    """Writes the rows of one batch (one variant) as one Parquet file,
    atomically, named after its variant and first sample: a sample is in
    one batch only, so that names never collide, and a study of 10,000
    samples reads back 20,000 rows from a hundred files, not 20,000."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not rows:
        return
    full = []
    for row in rows:
        record = {name: row.get(name) for name in schema.names}
        for name, value in record.items():
            kind = schema.field(name).type
            if value is None and name.startswith("drawn_") and pa.types.is_list(kind):
                record[name] = []
            elif value is None and pa.types.is_floating(kind):
                record[name] = math.nan
        full.append(record)
    table = pa.Table.from_pylist(full, schema=schema)
    first = rows[0]
    final = os.path.join(folder, f"{first['variant']}-{first['sample']:07d}.parquet")
    with atomic_write(final) as temporary:
        pq.write_table(table, temporary)


def _result_files(folder: str) -> list:
    """The study's finished Parquet files (a hidden one is being written)."""
    results = os.path.join(folder, "results")
    if not os.path.isdir(results):
        return []
    return sorted(
        os.path.join(results, f)
        for f in os.listdir(results)
        if f.endswith(".parquet") and not f.startswith(".")
    )


def read_results(folder: str):
    """Returns the study's rows as a pandas DataFrame (empty if none)."""
    import pandas as pd

    files = _result_files(folder)
    if not files:
        return pd.DataFrame()
    return pd.read_parquet(files)


def prepare_study(study: Study, folder: str, *, resume: bool = False) -> set:
    """Creates the study folder (``folder``/study.yaml, results/) or, with
    ``resume``, checks that it holds this study; returns the (variant,
    sample index) pairs it already holds. StudyError if ``folder`` holds
    another study, or any study without ``resume``, or, with ``resume``,
    files but no study.yaml."""
    from pydrake.common.yaml import yaml_dump

    path = os.path.join(folder, "study.yaml")
    record = dataclasses.asdict(study)
    if os.path.exists(path):
        if not resume:
            raise StudyError(
                f"--output-dir {folder} already holds a study; use --resume to "
                "continue it or choose another folder"
            )
        from pydrake.common.yaml import yaml_load_data

        with open(path) as f:
            old = yaml_load_data(f.read())
        for key in ("scenario", "variants", "build", "band"):
            if old.get(key) != record[key]:
                raise StudyError(
                    f"--resume: the {key} differ from those of the study in {folder}; "
                    "resume with the same scenario and options"
                )
    elif resume and os.path.isdir(folder) and os.listdir(folder):
        raise StudyError(f"--resume: {folder} holds no study.yaml")
    os.makedirs(os.path.join(folder, "results"), exist_ok=True)
    write_text(path, yaml_dump(record))
    done = read_columns(folder, ("variant", "sample"))
    if not done:
        return set()
    return set(zip(done["variant"], map(int, done["sample"]), strict=True))


def read_columns(folder: str, names) -> dict:
    """{name: list of values} of the study's rows, read with pyarrow (the
    study wrote them with it; pandas takes 0.4 s to import); {} if there are
    none. A column a file lacks (an older study, resumed) is None there."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    files = _result_files(folder)
    if not files:
        return {}
    tables = []
    for path in files:
        # ParquetFile, not read_table: its datasets import pandas.
        file = pq.ParquetFile(path)
        present = set(file.schema_arrow.names)
        tables.append(file.read(columns=[c for c in names if c in present]))
    table = pa.concat_tables(tables, promote_options="default")
    # Through lists: pyarrow's to_numpy imports pandas too.
    return {
        name: table.column(name).to_pylist()
        if name in table.column_names
        else [None] * table.num_rows
        for name in names
    }
