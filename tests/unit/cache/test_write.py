"""The cache's ``.npy`` files written row batch by row batch, the count unknown until the end."""

from __future__ import annotations

import numpy as np
import pytest

from womd_tools.cache.write import _NpyRows


@pytest.mark.parametrize("row_shape", [(16, 4, 5), (), (1,) * 30])
def test_rows_appended_in_batches_are_the_file_np_save_writes(tmp_path, row_shape):
    rng = np.random.default_rng(0)
    batches = [rng.normal(size=(n, *row_shape)).astype(np.float16) for n in (2, 0, 1)]
    rows = _NpyRows(tmp_path / "rows.npy", np.dtype(np.float16))
    for batch in batches:
        rows.append(batch)
    rows.close()
    expected = np.concatenate(batches)
    np.save(tmp_path / "saved.npy", expected)
    assert (tmp_path / "rows.npy").read_bytes() == (tmp_path / "saved.npy").read_bytes()
    np.testing.assert_array_equal(np.load(tmp_path / "rows.npy"), expected)
