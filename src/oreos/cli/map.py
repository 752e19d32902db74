"""``oreos map``: look into a place map, check it, grow it session by session.

``info``, ``verify`` (every file's SHA-256), ``add`` (a new session from a
dataset, described with the map's model; the old places are copied, not
described again), ``merge``, ``remove`` (a session), ``index`` (rebuild the
search index) and ``show`` (the places' trajectory as a PNG). Every write
replaces the map folder whole or not at all.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from oreos.cli.common import console, count, handle_errors, kept_as_it_was, progress
from oreos.cli.options import EveryM, ForceOutput, Frames, MapWeights, Poses, PoseTopic, Topic, int_option

map_app = typer.Typer(name="map", help="Inspect, verify and grow place maps (sessions, merge, index).",
                      no_args_is_help=True, add_completion=False)


def register(app: typer.Typer) -> None:
    app.add_typer(map_app, name="map")


def _size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.iterdir() if p.is_file())


def map_summary(map_dir: Path) -> dict[str, Any]:
    """What ``oreos map info`` prints, as a dict (no array is read)."""
    from oreos.map.frames import describe_frame, frame_of
    from oreos.map.place_map import PlaceMap

    manifest = PlaceMap.read_manifest(map_dir)
    pm = PlaceMap.load(map_dir)
    size = _size(map_dir)
    entry = manifest.get("index") or {"kind": "none saved (built at load)"}
    params = ", ".join(f"{k} {v}" for k, v in entry.items() if k in ("nlist", "nprobe", "codec", "ef_search"))
    return {
        "path": str(map_dir), "places": len(pm), "layout": manifest.get("layout", 1),
        "sessions": pm.sessions, "sensor": f"{pm.sensor.name} ({pm.sensor.rows}x{pm.sensor.cols})",
        "model": f"{pm.model.get('arch')} {str(pm.model.get('weights_sha256'))[:18]}... from {pm.model.get('weights_source')}",
        "size_bytes": size, "bytes_per_place": size / len(pm),
        "index": entry["kind"] + (f" ({params})" if params else ""),
        "shared_scans": pm.place_scan is not None, "cloud_voxel_m": pm.cloud_voxel_m,
        "world_frame": describe_frame(frame_of(pm.info)),
    }


@map_app.command("info")
@handle_errors
def info_cmd(map_dir: Path = typer.Argument(..., help="Map folder (made by `oreos build-map`).")) -> None:
    """Places, sessions, sensor, model, size on disk and search index of a map (reads no array)."""
    s = map_summary(map_dir)
    console.print(f"[bold]{s['path']}[/]: {count(s['places'], 'place')} in {count(len(s['sessions']), 'session')}, layout {s['layout']}",
                  highlight=False, soft_wrap=True)
    console.print(f"  sensor  {s['sensor']}\n  model   {s['model']}\n  index   {s['index']}\n"
                  f"  size    {s['size_bytes'] / 1e6:,.1f} MB on disk, {s['bytes_per_place'] / 1e3:.1f} kB a place"
                  f"{' (places share scans)' if s['shared_scans'] else ''}; clouds at {s['cloud_voxel_m']:g} m voxels\n"
                  f"  world   {s['world_frame']}", highlight=False, soft_wrap=True)
    for sess in s["sessions"]:
        extra = f"  {sess.get('dataset')}" if sess.get("dataset") else ""
        console.print(f"  session {sess['id']:>3}  {sess['num_places']:>9,} {'place ' if sess['num_places'] == 1 else 'places'}  {sess['name']}{extra}", highlight=False, soft_wrap=True)


@map_app.command("verify")
@handle_errors
def verify_cmd(map_dir: Path = typer.Argument(..., help="Map folder.")) -> None:
    """Check every file's SHA-256 and that poses and descriptors are finite (reads the whole map)."""
    import time

    from oreos.map.place_map import PlaceMap

    t0 = time.perf_counter()
    pm = PlaceMap.load(map_dir, verify=True)
    console.print(f"{map_dir}: ok, {count(len(pm), 'place')}, {_size(Path(map_dir)) / 1e6:,.1f} MB checked in "
                  f"{time.perf_counter() - t0:.1f} s", highlight=False, soft_wrap=True)


@map_app.command("add")
@handle_errors
def add_cmd(
    map_dir: Path = typer.Argument(..., help="Map folder to add the session to (rewritten whole, atomically)."),
    data: Path = typer.Argument(..., help="Dataset with poses in the map's world frame (as for build-map)."),
    name: str = typer.Option(None, "--name", help="Name of the new session (default: the dataset's)."),
    frames: Frames = None,
    every_m: EveryM = 1.0,
    weights: MapWeights = None,
    topic: Topic = None,
    pose_topic: PoseTopic = None,
    poses: Poses = None,
) -> None:
    """Add a session to a map without rebuilding it: only the new scans are described."""
    from oreos.cli.build_map import check_frames, dataset_options
    from oreos.datasets.factory import open_dataset
    from oreos.localization.localizer import load_map_model
    from oreos.map.ops import add_session
    from oreos.map.folder import check_model_matches
    from oreos.map.place_map import PlaceMap
    from oreos.storage.outputs import check_output, locked

    manifest = PlaceMap.read_manifest(map_dir)
    check_output(map_dir, "map", inputs=[data, weights, poses])
    kept_as_it_was(map_dir)
    model = load_map_model(manifest, map_dir, weights)
    check_model_matches(manifest, model, map_dir)
    base = PlaceMap.load(map_dir)
    dataset = open_dataset(data, sensor=base.sensor.name, **dataset_options(data, topic, pose_topic, poses))
    try:
        check_frames(dataset, frames)
        with progress() as bar:
            task = bar.add_task("describing", total=None, info="")
            new = PlaceMap.build(dataset, model, every_m=every_m or None, frames=frames, sensor=base.sensor,
                                 cloud_voxel_m=base.cloud_voxel_m,
                                 on_progress=lambda d, t: bar.update(task, completed=d, total=t, info=f"{d}/{t} places"))
    finally:
        if hasattr(dataset, "close"):
            dataset.close()
    with locked(map_dir):
        add_session(map_dir, new, name=name)
    s = map_summary(map_dir)
    console.print(f"added {count(len(new), 'place')} as session {s['sessions'][-1]['id']} to [bold]{map_dir}[/]: "
                  f"{count(s['places'], 'place')} in {count(len(s['sessions']), 'session')}, index {s['index']}", highlight=False, soft_wrap=True)


@map_app.command("merge")
@handle_errors
def merge_cmd(
    a: Path = typer.Argument(..., help="First map (its index training and session ids are kept)."),
    b: Path = typer.Argument(..., help="Second map (same model, sensor and voxel; its sessions are renumbered)."),
    out: Path = typer.Option(..., "--out", "-o", help="Map folder to write (new, empty, or an oreos map: replaced)."),
    force: ForceOutput = False,
    same_frame: bool = typer.Option(False, "--same-frame", help="The maps' poses are in one world frame, though "
                                    "they were built from different datasets or pose sources."),
    transform: str = typer.Option(None, "--transform", metavar="FILE|x,y,yaw_deg", help="The pose of B's world "
                                  "frame in A's: a file with a 4x4 matrix (or a 3x4 KITTI line), or x,y,yaw_deg; "
                                  "B's poses are moved by it."),
) -> None:
    """Merge two maps of the same model into a new one, in A's world frame.

    Maps built from one dataset and pose source (as each map records) merge as they are; others are refused
    unless --same-frame says their poses share a frame or --transform moves B's poses into A's frame.
    """
    from oreos.errors import ConfigError
    from oreos.map.frames import parse_transform
    from oreos.map.ops import merge_maps
    from oreos.storage.outputs import check_output

    if same_frame and transform is not None:
        raise ConfigError("give --same-frame (the maps share a world frame) or --transform (B's world in A's), not both")
    T = None if transform is None else parse_transform(transform)
    check_output(out, "map", force=force, inputs=[a, b])
    kept_as_it_was(out)
    merge_maps(a, b, out, force=force, same_frame=same_frame, transform=T)
    s = map_summary(out)
    console.print(f"wrote [bold]{out}[/]: {count(s['places'], 'place')} in {count(len(s['sessions']), 'session')}, index {s['index']}",
                  highlight=False, soft_wrap=True)


@map_app.command("remove")
@handle_errors
def remove_cmd(
    map_dir: Path = typer.Argument(..., help="Map folder (rewritten whole, atomically)."),
    session: int = int_option(..., "--session", lo=0, hi=1_000_000, help="Id of the session to remove (see "
                              "`oreos map info`)."),
) -> None:
    """Remove a session's places from a map."""
    from oreos.map.ops import remove_session
    from oreos.storage.outputs import locked

    kept_as_it_was(map_dir)
    with locked(map_dir):
        remove_session(map_dir, session)
    s = map_summary(map_dir)
    console.print(f"removed session {session} from [bold]{map_dir}[/]: {count(s['places'], 'place')} left in "
                  f"{count(len(s['sessions']), 'session')}", highlight=False, soft_wrap=True)


@map_app.command("index")
@handle_errors
def index_cmd(
    map_dir: Path = typer.Argument(..., help="Map folder."),
    kind: str = typer.Option("auto", "--kind", help="exact, ivf (trained on the map's descriptors), hnsw, or auto "
                             "(exact below 50,000 places)."),
) -> None:
    """Rebuild and save the map's search index."""
    from oreos.map.ops import reindex
    from oreos.storage.outputs import locked

    kept_as_it_was(map_dir)
    with locked(map_dir):
        reindex(map_dir, kind)
    console.print(f"{map_dir}: index {map_summary(map_dir)['index']}", highlight=False, soft_wrap=True)


@map_app.command("show")
@handle_errors
def show_cmd(
    map_dir: Path = typer.Argument(..., help="Map folder."),
    out: Path = typer.Option(..., "--out", "-o", help="PNG file to write."),
    force: bool = typer.Option(False, "--force", help="Replace an existing file."),
) -> None:
    """Draw the places' trajectory, one colour a session, as a PNG."""
    from oreos.errors import OutputError
    from oreos.plots.map import trajectory_png
    from oreos.map.place_map import PlaceMap

    if out.suffix.lower() != ".png":
        raise OutputError(f"--out {out}: must end in .png")
    if out.is_dir():
        raise OutputError(f"--out {out}: is a folder; give a file name")
    if out.exists() and not force:
        raise OutputError(f"--out {out}: exists; pass --force to replace it")
    trajectory_png(PlaceMap.load(map_dir), out)
    console.print(f"wrote {out}", highlight=False, soft_wrap=True)
