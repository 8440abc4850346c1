"""Arrow arrays built from buffers (morpinet_data.core.arrow) against pyarrow's own conversions.

Real data: the columns of the embedded sample's IMU 4 export (data/sample).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from morpinet_data.core.arrow import binary_array, from_numpy, repeat_string, table, to_numpy
from morpinet_data.ingest.dot_csv import DotExport


def _columns(export: DotExport) -> dict[str, np.ndarray]:
    d = export.data
    accel = d["accel_x_mps2"].to_numpy()
    return {
        "float64": accel,
        "float32": accel.astype(np.float32),
        "int64": d["packet_counter"].to_numpy(),
        "int32": d["packet_counter"].to_numpy().astype(np.int32),
        "uint16": (d["packet_counter"].to_numpy() % 65536).astype(np.uint16),
        "bool": d["accel_x_mps2"].to_numpy() > 0,
        "strided": d["sample_time_fine_us"].to_numpy()[::3],
        "big_endian": accel.astype(">f8"),
    }


def test_from_numpy_equals_pa_array(export_g4: DotExport) -> None:
    for name, values in _columns(export_g4).items():
        ours = from_numpy(values)
        theirs = pa.array(values.astype(values.dtype.newbyteorder("=")))
        assert ours.type == theirs.type, name
        assert ours.equals(theirs), name
        ours.validate(full=True)


def test_from_numpy_mask_gives_nulls(export_g4: DotExport) -> None:
    values = export_g4.data["gyro_z_dps"].to_numpy().copy()
    values[::7] = np.nan
    mask = np.isnan(values)
    ours = from_numpy(values, mask=mask)
    assert ours.null_count == int(mask.sum()) > 0
    assert ours.equals(pa.array(values, mask=mask))
    assert from_numpy(values, mask=np.zeros(values.size, bool)).null_count == 0


def test_from_numpy_refuses_what_it_cannot_view(export_g4: DotExport) -> None:
    with pytest.raises(ValueError, match="1-D"):
        from_numpy(np.zeros((2, 3)))
    with pytest.raises(TypeError, match="unsupported dtype"):
        from_numpy(np.array(["a", "b"]))


def test_to_numpy_round_trip(export_g4: DotExport) -> None:
    for name, values in _columns(export_g4).items():
        if values.dtype == np.bool_:
            continue
        arr = pa.array(values.astype(values.dtype.newbyteorder("=")))
        back = to_numpy(arr)
        assert back.dtype == values.dtype.newbyteorder("="), name
        np.testing.assert_array_equal(back, values)
        # a slice (non-zero offset) and a chunked array of two slices
        np.testing.assert_array_equal(to_numpy(arr.slice(5, 40)), values[5:45])
        chunked = pa.chunked_array([arr.slice(0, 10), arr.slice(10)])
        np.testing.assert_array_equal(to_numpy(chunked), values)
    with pytest.raises(ValueError, match="nulls"):
        to_numpy(pa.array([1.0, None]))
    with pytest.raises(TypeError, match="unsupported type"):
        to_numpy(pa.array(["x"]))


def test_binary_and_string_arrays(export_g4: DotExport) -> None:
    lines = [str(v).encode() for v in export_g4.data["sample_time_fine_us"].head(500).to_list()]
    lines[3] = b""
    ours = binary_array(lines)
    assert ours.equals(pa.array(lines, pa.large_binary()))
    assert binary_array([]).equals(pa.array([], pa.large_binary()))
    rep = repeat_string("morpi_train/k", 17)
    assert rep.equals(pa.repeat(pa.scalar("morpi_train/k"), 17))
    assert repeat_string("é", 0).equals(pa.array([], pa.string()))


def test_table_checks_the_schema(export_g4: DotExport) -> None:
    schema = pa.schema([("a", pa.float64()), ("n", pa.int64())])
    d = export_g4.data
    t = table([from_numpy(d["accel_x_mps2"].to_numpy()), from_numpy(d["line"].to_numpy())], schema)
    assert t.schema == schema and t.num_rows == d.height
    with pytest.raises(TypeError, match="column 'a': int64, the schema says double"):
        table([from_numpy(d["line"].to_numpy()), from_numpy(d["line"].to_numpy())], schema)


_PIPE = """\
# Two published trajectories (d, and the gain crop morpi_train/n of the public dataset).
schema_version: 1
name: nopandas
description: the dataset build without pandas (tests/test_arrow.py)
recordings:
  - {name: d, source: published, split: train}
  - {name: morpi_train/n, source: published, split: morpi_gain}
"""


def test_dataset_build_never_imports_pandas(data_root: Path, tmp_path: Path) -> None:
    """Import + windows + card of published recordings in a fresh process: pandas stays
    out (pyarrow's pa.array would import it, some 0.2 s, wherever it is installed)."""
    pytest.importorskip("pandas")  # only meaningful where pandas is installed
    pipe = tmp_path / "nopandas.yaml"
    pipe.write_text(_PIPE)
    code = (
        "import sys; from pathlib import Path; from morpinet_data import api; "
        f"api.windows(Path({str(pipe)!r}), Path({str(data_root)!r}), Path({str(tmp_path)!r}), "
        "jobs=2, import_published=True); print('pandas' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert (tmp_path / "datasets" / "nopandas" / "dataset.json").is_file()
    assert out.stdout.strip().splitlines()[-1] == "False"
