"""LeRobot's ``aggregate_datasets`` plus a repair of the episode-metadata file pointers it gets wrong.

LeRobot 0.6.1 offsets each source episode's ``meta/episodes/{chunk,file}_index`` by the destination's current
file, but packs several source metadata files into one destination file. A source written one episode per file
(as ``DoughRecorder`` does, for crash safety) therefore comes out pointing at files that do not exist; loading
still works (all files are globbed), but aggregating that result again fails. The repair sets each row's pointer
to the file that really holds it.

LeRobot also appends every source metadata file to the growing destination file by re-reading and re-writing it,
which is quadratic in the number of episodes for recorder output. Each source is therefore aggregated through a
view whose episode metadata is one file (data and videos are the source's own, linked). Unpacked, LeRobot
still round-trips every data file through ``datasets`` (features, fingerprints, image re-embedding); here each
file is re-indexed and written with pyarrow instead, its image bytes untouched.
"""

from __future__ import annotations

import contextlib
import functools
import shutil
import tempfile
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

    aggr_root = Path(aggr_root)
    aggr_root.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=aggr_root.parent, prefix=f".{aggr_root.name}.views-") as tmp:
        views = [_one_metadata_file_view(Path(r), Path(tmp) / str(k)) for k, r in enumerate(roots)]
        with (
            _without_bars(lerobot_aggregate),
            _unpacked_data_copy(lerobot_aggregate, enabled=not concatenate),
        ):
            lerobot_aggregate.aggregate_datasets(
                list(repo_ids),
                aggr_repo_id,
                roots=views,
                aggr_root=aggr_root,
                concatenate_data=concatenate,
                concatenate_videos=concatenate,
            )
    repair_episode_file_pointers(aggr_root)


def _one_metadata_file_view(root: Path, view: Path) -> Path:
    """``root`` itself if its episode metadata is one file, else a view of it whose metadata is one file.

    The view links the source's data and video folders and copies the small meta files, so the source is only
    read. Rows keep every column; only their metadata-file pointers change (all to chunk 0, file 0).
    """
    files = sorted(root.glob("meta/episodes/chunk-*/file-*.parquet"))
    if len(files) <= 1:
        return root
    (view / "meta").mkdir(parents=True)
    for item in (root / "meta").iterdir():
        if item.name == "episodes":
            continue
        (shutil.copytree if item.is_dir() else shutil.copy2)(item, view / "meta" / item.name)
    for name in ("data", "videos", "images"):
        if (root / name).exists():
            (view / name).symlink_to((root / name).resolve(), target_is_directory=True)
    table = pa.concat_tables([pq.read_table(f) for f in files], promote_options="default")
    table = table.sort_by("episode_index")
    for name in (_CHUNK, _FILE):
        i = table.schema.get_field_index(name)
        zeros = pa.array([0] * table.num_rows, type=table.schema.field(i).type)
        table = table.set_column(i, table.schema.field(i), zeros)
    out = view / "meta" / "episodes" / "chunk-000" / "file-000.parquet"
    out.parent.mkdir(parents=True)
    pq.write_table(table, out)
    return view


@contextlib.contextmanager
def _unpacked_data_copy(module: ModuleType, enabled: bool) -> Iterator[None]:
    """Swap LeRobot's ``aggregate_data`` for :func:`_aggregate_data_unpacked` while aggregating unpacked."""
    original = module.aggregate_data
    if enabled:
        module.aggregate_data = _aggregate_data_unpacked  # type: ignore[attr-defined]
    try:
        yield
    finally:
        module.aggregate_data = original  # type: ignore[attr-defined]


def _aggregate_data_unpacked(
    src_meta, dst_meta, data_idx, data_files_size_in_mb, chunk_size, concatenate_data
):
    """LeRobot's ``aggregate_data`` with ``concatenate_data=False``: one destination file per source file.

    The same re-indexing as LeRobot's ``update_data_df`` (episode, frame and task indices offset into the
    destination) and the same one-row-group-per-episode layout, on arrow tables.
    """
    import numpy as np
    from lerobot.datasets.io_utils import write_table_one_row_group_per_episode
    from lerobot.datasets.utils import DEFAULT_DATA_PATH, update_chunk_file_indices

    sources = sorted(
        {
            (int(c), int(f))
            for c, f in zip(
                src_meta.episodes["data/chunk_index"], src_meta.episodes["data/file_index"], strict=True
            )
        }
    )
    src_to_dst = {}
    for chunk, file in sources:
        dst_path = dst_meta.root / DEFAULT_DATA_PATH.format(
            chunk_index=data_idx["chunk"], file_index=data_idx["file"]
        )
        if dst_path.exists():
            data_idx["chunk"], data_idx["file"] = update_chunk_file_indices(
                data_idx["chunk"], data_idx["file"], chunk_size
            )
            dst_path = dst_meta.root / DEFAULT_DATA_PATH.format(
                chunk_index=data_idx["chunk"], file_index=data_idx["file"]
            )
        table = pq.read_table(src_meta.root / DEFAULT_DATA_PATH.format(chunk_index=chunk, file_index=file))
        tasks = src_meta.tasks.index.take(table["task_index"].to_numpy())
        columns = {
            "episode_index": table["episode_index"].to_numpy() + dst_meta.info.total_episodes,
            "index": table["index"].to_numpy() + dst_meta.info.total_frames,
            "task_index": dst_meta.tasks.loc[tasks, "task_index"].to_numpy(),
        }
        for name, values in columns.items():
            i = table.schema.get_field_index(name)
            field = table.schema.field(i)
            table = table.set_column(i, field, pa.array(np.asarray(values), type=field.type))
        dst_path.parent.mkdir(parents=True, exist_ok=True)
        write_table_one_row_group_per_episode(table, dst_path)
        src_to_dst[(chunk, file)] = (data_idx["chunk"], data_idx["file"])
    data_idx["src_to_dst"] = src_to_dst
    return data_idx


@contextlib.contextmanager
def _without_bars(module: ModuleType) -> Iterator[None]:
    """LeRobot's aggregation draws a bar per pass over the sources; the callers show their own progress."""
    original = module.tqdm
    module.tqdm = SimpleNamespace(tqdm=functools.partial(tqdm.tqdm, disable=True))  # type: ignore[attr-defined]
    try:
        yield
    finally:
        module.tqdm = original  # type: ignore[attr-defined]
