"""LeRobot's ``aggregate_datasets`` plus a repair of the episode-metadata file pointers it gets wrong.

LeRobot 0.6.1 offsets each source episode's ``meta/episodes/{chunk,file}_index`` by the destination's current
file, but packs several source metadata files into one destination file. A source written one episode per file
(as ``DoughRecorder`` does, for crash safety) therefore comes out pointing at files that do not exist; loading
still works (all files are globbed), but aggregating that result again fails. The repair sets each row's pointer
to the file that really holds it.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Iterator, Sequence
from pathlib import Path
from types import ModuleType, SimpleNamespace

import pyarrow as pa
import pyarrow.parquet as pq
import tqdm

_CHUNK = "meta/episodes/chunk_index"
_FILE = "meta/episodes/file_index"


def repair_episode_file_pointers(root: str | Path) -> int:
    """Point every episode-metadata row at the parquet file it lives in; returns the files rewritten."""
    rewritten = 0
    for path in sorted(Path(root, "meta", "episodes").glob("chunk-*/file-*.parquet")):
        chunk = int(path.parent.name.split("-")[1])
        file = int(path.stem.split("-")[1])
        table = pq.read_table(path)
        chunks, files = table[_CHUNK].to_pylist(), table[_FILE].to_pylist()
        if all(c == chunk for c in chunks) and all(f == file for f in files):
            continue
        for name, value in ((_CHUNK, chunk), (_FILE, file)):
            i = table.schema.get_field_index(name)
            column = pa.array([value] * table.num_rows, type=table.schema.field(i).type)
            table = table.set_column(i, table.schema.field(i), column)
        tmp = path.with_suffix(".tmp")
        pq.write_table(table, tmp)
        tmp.replace(path)
        rewritten += 1
    return rewritten


def aggregate_dough_datasets(
    repo_ids: Sequence[str],
    aggr_repo_id: str,
    roots: Sequence[str | Path],
    aggr_root: str | Path,
    concatenate: bool = True,
) -> None:
    """``lerobot.datasets.aggregate.aggregate_datasets`` whose output can itself be aggregated again.

    ``concatenate=False`` keeps one data (and video) file per source file instead of packing them. LeRobot packs
    by re-reading and re-writing the growing destination file for every source file, which is quadratic in the
    dataset size: for recorder output (one file per episode) at the thesis size that takes far longer than the
    recording itself.
    """
    import lerobot.datasets.aggregate as lerobot_aggregate

    with _without_bars(lerobot_aggregate):
        lerobot_aggregate.aggregate_datasets(
            list(repo_ids),
            aggr_repo_id,
            roots=[Path(r) for r in roots],
            aggr_root=Path(aggr_root),
            concatenate_data=concatenate,
            concatenate_videos=concatenate,
        )
    repair_episode_file_pointers(aggr_root)


@contextlib.contextmanager
def _without_bars(module: ModuleType) -> Iterator[None]:
    """LeRobot's aggregation draws a bar per pass over the sources; the callers show their own progress."""
    original = module.tqdm
    module.tqdm = SimpleNamespace(tqdm=functools.partial(tqdm.tqdm, disable=True))  # type: ignore[attr-defined]
    try:
        yield
    finally:
        module.tqdm = original  # type: ignore[attr-defined]
