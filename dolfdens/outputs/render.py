"""Pictures of the deformed section with pyvista (VTK), off-screen: stills and an animation.

The renderer reads a run's ``fields.xdmf`` with pyvista's XDMF reader (VTK's ``vtkXdmfReader``,
the reader ParaView calls "XDMF Reader") — the same file a user opens in ParaView — and draws the
6-node cells of each frame at their deformed positions, their curved edges subdivided, coloured by
one field, with the lumens and the outline of the section drawn as lines. It runs without a
display: when no X server is there, VTK is pointed at its EGL (or OSMesa) window before it is
imported. pyvista is optional (``tools/setup.sh`` installs it into the project's venv); callers
check :func:`available` and fall back to the matplotlib pictures of :mod:`dolfdens.outputs.pictures`.

All functions run on one process (rank 0 of a run); they take a run folder and write PNG or GIF
files. VTK must not be loaded into a process that holds gmsh and the FEniCSx libraries: the VTK
wheel is built with the other C++ string ABI, and its regular-expression code then runs on theirs
and aborts (measured: ``std::bad_alloc`` in ``vtkScalarBarActor`` after a run in the same
process). A run therefore renders through :func:`render_in_subprocess`, a fresh Python that loads
only pyvista. Units: µm (positions), MPa (stress).
"""
from __future__ import annotations

import ctypes.util
import dataclasses
import os
import pathlib
import subprocess
import sys

import numpy as np
from mpi4py import MPI

from dolfdens.errors import InputError
from dolfdens.log import Progress
from dolfdens.outputs import run_folder


@dataclasses.dataclass(frozen=True)
class Field:
    """A field the renderer can colour the section by."""

    array: str          # its name in fields.xdmf
    label: str          # the colour bar's title
    colormap: str
    symmetric: bool     # colour limits ±max|value| (a signed field) rather than [0, max]
    categorical: bool = False


#: The fields of ``fields.xdmf`` that :func:`render_stills` and :func:`render_movie` can show.
FIELDS = {
    "horizontal_displacement": Field("horizontal displacement", "horizontal displacement (µm)", "coolwarm", True),
    "stress": Field("von Mises stress (MPa, in-plane)", "von Mises stress (MPa)", "viridis", False),
    "tracheid": Field("tracheid", "tracheid", "tab20", False, categorical=True),
}

#: How many times each curved (quadratic) cell edge is halved when the surface is drawn: in stills,
#: and in the frames of an animation (coarser: one level costs about 4× the time of the one below).
STILL_SUBDIVISION, MOVIE_SUBDIVISION = 2, 1


def _choose_headless_window() -> None:
    """Without an X display, make VTK open an EGL window (or OSMesa's) instead of failing on X.

    Must run before VTK is first imported; a choice the user made (``VTK_DEFAULT_OPENGL_WINDOW``)
    is kept.
    """
    if os.environ.get("DISPLAY") or "VTK_DEFAULT_OPENGL_WINDOW" in os.environ:
        return
    if ctypes.util.find_library("EGL"):
        os.environ["VTK_DEFAULT_OPENGL_WINDOW"] = "vtkEGLRenderWindow"
    elif ctypes.util.find_library("OSMesa"):
        os.environ["VTK_DEFAULT_OPENGL_WINDOW"] = "vtkOSOpenGLRenderWindow"


def available() -> bool:
    """Whether pyvista is installed here (found, not imported: see the module's note on processes)."""
    import importlib.util

    return importlib.util.find_spec("pyvista") is not None


def _pyvista():
    _choose_headless_window()
    try:
        import pyvista
    except ImportError as error:
        raise InputError(f"rendering needs pyvista, which is not importable here ({error}); tools/setup.sh "
                         "installs it into the project's venv (or: pip install pyvista)") from None
    pyvista.OFF_SCREEN = True
    return pyvista


@dataclasses.dataclass
class Frames:
    """The frames of a run's ``fields.xdmf``: times (s), radial strains and temperatures (°C; P3,
    NaN otherwise), both from the history."""

    reader: object
    times: np.ndarray
    strains: np.ndarray
    temperatures: np.ndarray

    def mesh(self, index: int):
        """The deformed section of frame ``index`` (a pyvista UnstructuredGrid, µm)."""
        self.reader.set_active_time_value(float(self.times[index]))
        mesh = self.reader.read()
        return mesh[0] if hasattr(mesh, "n_blocks") else mesh

    def nearest(self, strain: float) -> int:
        """The frame whose strain is nearest to ``strain`` (fraction); the last frame without a history."""
        if not np.isfinite(self.strains).any():
            return len(self.times) - 1
        return int(np.nanargmin(np.abs(self.strains - strain)))

    def nearest_temperature(self, temperature: float) -> int:
        """The frame whose temperature is nearest to ``temperature`` (°C); the first such frame when
        the temperature holds at its end value. Raises InputError for a run without temperatures."""
        if not np.isfinite(self.temperatures).any():
            raise InputError("the run's history has no temperature (only P3 runs have one): choose stills by strain")
        return int(np.nanargmin(np.abs(self.temperatures - temperature)))


def read_frames(folder: str | pathlib.Path) -> Frames:
    """Open a run folder's ``fields.xdmf`` with pyvista's XDMF reader.

    Frame strains and temperatures are interpolated (linearly in time) from ``history.csv``; NaN
    without one (temperatures: without its ``temperature_C`` column).
    """
    files = run_folder.RunFolder(folder)
    if not files.fields.is_file() or not files.fields_data.is_file():
        raise InputError(f"{files.path} has no {run_folder.FIELDS} and {run_folder.FIELDS_DATA} "
                         "(the run wrote no deformed frames; is it a run folder?)")
    pv = _pyvista()
    reader = pv.get_reader(str(files.fields))
    times = np.array(reader.time_values, dtype=float)
    if len(times) == 0:
        raise InputError(f"{files.fields} holds no frames")
    history = run_folder.run_history(folder)
    nothing = np.full(len(times), np.nan)
    if len(history.get("time_s", [])) >= 2:
        strains = np.interp(times, history["time_s"], history["strain"])
        temperatures = np.interp(times, history["time_s"], history["temperature_C"]) \
            if "temperature_C" in history else nothing
    else:
        strains = temperatures = nothing
    return Frames(reader, times, strains, temperatures)


def _field(name: str) -> Field:
    if name not in FIELDS:
        raise InputError(f"field {name!r}: choose one of {', '.join(FIELDS)}")
    return FIELDS[name]


def _scalars(mesh, field: Field) -> np.ndarray:
    if field.array not in mesh.array_names:
        raise InputError(f"the run's {run_folder.FIELDS} has no array {field.array!r} "
                         f"(it has: {', '.join(mesh.array_names)})")
    values = np.asarray(mesh[field.array], dtype=float)
    if field.categorical:
        # neighbouring tracheids have consecutive ids: spread them over the 20 colours
        return (np.rint(values).astype(np.int64) * 7) % 20
    return values


def _limits(meshes, field: Field) -> tuple[float, float]:
    if field.categorical:
        return (0.0, 19.0)
    values = np.concatenate([_scalars(m, field) for m in meshes])
    values = values[np.isfinite(values)]
    if values.size == 0:
        return (-1.0, 1.0) if field.symmetric else (0.0, 1.0)
    if field.symmetric:
        bound = float(np.max(np.abs(values))) or 1.0
        return (-bound, bound)
    return (0.0, float(np.percentile(values, 99.5)) or 1.0)


def _frame_title(frames: Frames, index: int) -> str:
    strain = frames.strains[index]
    time = frames.times[index]
    temperature = frames.temperatures[index]
    # VTK's own font has no Greek letters, nor a degree sign
    title = f"radial strain {strain:.1%}  (t = {time:.3g} s)" if np.isfinite(strain) else f"t = {time:.3g} s"
    return f"T = {temperature:.1f} C, {title}" if np.isfinite(temperature) else title


def _surface(mesh, subdivision: int):
    """The polygons of the quadratic cells, their curved edges halved ``subdivision`` times."""
    try:
        return mesh.extract_surface(nonlinear_subdivision=subdivision, algorithm="dataset_surface")
    except TypeError:  # pyvista before 0.47 has one algorithm and no keyword for it
        return mesh.extract_surface(nonlinear_subdivision=subdivision)


#: The three edges of a 6-node triangle in VTK order (v0 v1 v2 m01 m12 m20): (end, end, mid-side).
_EDGES = np.array([[0, 1, 3], [1, 2, 4], [2, 0, 5]])


def boundary_edges(cells: np.ndarray) -> np.ndarray:
    """(k, 3) edges (end, end, mid-side node) that belong to one cell only — the lumens' walls and
    the outline of the section — of (n, 6) quadratic triangles in VTK node order."""
    edges = cells[:, _EDGES].reshape(-1, 3)
    ends = np.sort(edges[:, :2], axis=1)
    _, first, counts = np.unique(ends, axis=0, return_index=True, return_counts=True)
    return edges[np.sort(first[counts == 1])]


def boundary_curves(mesh, points_per_edge: int = 5, edges: np.ndarray | None = None):
    """The boundary edges of a mesh of 6-node triangles as curved lines: each edge sampled at
    ``points_per_edge`` points of its quadratic interpolation. ``edges``: its
    :func:`boundary_edges` if known. Returns (pyvista PolyData, the edges)."""
    import pyvista

    if edges is None:
        cells = mesh.cells_dict.get(pyvista.CellType.QUADRATIC_TRIANGLE)
        if cells is None or len(cells) == 0:
            return pyvista.PolyData(), np.zeros((0, 3), dtype=np.int64)
        edges = boundary_edges(np.asarray(cells))
    if len(edges) == 0:
        return pyvista.PolyData(), edges
    s = np.linspace(0.0, 1.0, points_per_edge)[None, :, None]
    start, end, middle = (np.asarray(mesh.points)[edges[:, k]][:, None, :] for k in range(3))
    # the quadratic Lagrange interpolation through start (s = 0), middle (s = ½) and end (s = 1)
    curve = (1 - s) * (1 - 2 * s) * start + 4 * s * (1 - s) * middle + s * (2 * s - 1) * end
    points = curve.reshape(-1, 3)
    index = np.arange(len(points)).reshape(len(edges), points_per_edge)
    lines = np.hstack([np.full((len(edges), 1), points_per_edge), index]).ravel()
    return pyvista.PolyData(points, lines=lines), edges


def _draw(plotter, mesh, field: Field, limits, title: str, scalar_bar: bool, subdivision: int,
          edges: np.ndarray | None = None) -> np.ndarray:
    """One deformed section into the plotter's active view: the cells coloured, the lumens and the
    outline as black lines, a title. ``edges``: the section's :func:`boundary_edges`, if known
    (all frames share them); returns them."""
    surface = _surface(mesh, subdivision)
    surface[field.array] = _scalars(surface, field)
    bar = {"title": field.label, "vertical": False, "n_labels": 5, "fmt": "%.3g",
           "position_x": 0.2, "position_y": 0.07, "width": 0.6, "height": 0.05,
           "title_font_size": 14, "label_font_size": 12} if scalar_bar else None
    plotter.add_mesh(surface, scalars=field.array, cmap=field.colormap, clim=limits,
                     show_scalar_bar=scalar_bar and not field.categorical, scalar_bar_args=bar,
                     lighting=False, interpolate_before_map=True)
    if scalar_bar and not field.categorical and field.label in plotter.scalar_bars:
        # the numbers below the bar, the title above it (both above by default: they overlap)
        plotter.scalar_bars[field.label].SetTextPositionToPrecedeScalarBar()
    outline, edges = boundary_curves(mesh, points_per_edge=2 ** subdivision + 1, edges=edges)
    if outline.n_points:
        # lifted towards the camera by a hair, or the lines fight the cells for the same depth
        outline.points[:, 2] += 1e-3 * max(mesh.bounds[1] - mesh.bounds[0], mesh.bounds[3] - mesh.bounds[2])
        plotter.add_mesh(outline, color="black", line_width=2, lighting=False)
    plotter.add_text(title, position="upper_edge", font_size=10, color="black")
    return edges


def _smooth(plotter) -> None:
    """Anti-aliasing: without it, the outlines — many segments shorter than a pixel — come out dotted."""
    try:
        plotter.enable_anti_aliasing("ssaa")
    except Exception:  # a VTK or GL without the render passes it needs: sharper, not wrong
        pass


def _frame_camera(plotter, bounds, aspect: float) -> None:
    """Look at the section from +z, parallel projection, framing ``bounds`` (x0, x1, y0, y1) with a
    margin, the same for every panel and frame (so a densifying section visibly shrinks);
    ``aspect``: width / height of the view in pixels."""
    x0, x1, y0, y1 = bounds
    centre = ((x0 + x1) / 2, (y0 + y1) / 2, 0.0)
    plotter.camera_position = [(centre[0], centre[1], 10 * max(x1 - x0, y1 - y0)), centre, (0, 1, 0)]
    plotter.enable_parallel_projection()
    # the parallel scale is half the visible height; leave room for the title and the colour bar
    plotter.camera.parallel_scale = 0.5 * max(y1 - y0, (x1 - x0) / aspect) * 1.28


def _union_bounds(meshes) -> tuple[float, float, float, float]:
    bounds = np.array([m.bounds[:4] for m in meshes])
    return (bounds[:, 0].min(), bounds[:, 1].max(), bounds[:, 2].min(), bounds[:, 3].max())


def _panel_size(bounds, width: int) -> tuple[int, int]:
    x0, x1, y0, y1 = bounds
    ratio = min(max((y1 - y0) / max(x1 - x0, 1e-9), 0.4), 2.5)
    return width, int(round(width * ratio * 1.2 + 60))


def render_stills(folder: str | pathlib.Path, strains=(), field: str = "horizontal_displacement",
                  out: str | pathlib.Path | None = None, panel_width: int = 560,
                  temperatures=None) -> pathlib.Path:
    """The deformed section at each of ``strains`` (fractions; the stored frame nearest to each, its
    actual strain written above it) — or, for a P3 run, at each of ``temperatures`` (°C) — side by
    side in one PNG, on one colour scale and one frame.

    Parameters
    ----------
    folder
        A run folder with ``fields.xdmf``.
    strains
        Radial strains (fractions, e.g. 0.1, 0.3, 0.5).
    field
        One of :data:`FIELDS`.
    out
        The PNG to write (default: ``render_<field>.png`` in the run folder).
    panel_width
        Width of one panel in pixels.
    temperatures
        Instead of ``strains``: temperatures (°C) of a P3 run's stills.
    """
    pv = _pyvista()
    spec = _field(field)
    strains = [float(s) for s in strains]
    temperatures = None if temperatures is None else [float(t) for t in temperatures]
    if (temperatures is None and not strains) or (temperatures is not None and (strains or not temperatures)):
        raise InputError("render_stills needs at least one strain, or else at least one temperature")
    frames = read_frames(folder)
    indices = [frames.nearest(s) for s in strains] if temperatures is None else \
        [frames.nearest_temperature(t) for t in temperatures]
    meshes = [frames.mesh(k) for k in indices]
    limits = _limits(meshes, spec)
    bounds = _union_bounds(meshes)
    width, height = _panel_size(bounds, panel_width)
    plotter = pv.Plotter(off_screen=True, shape=(1, len(meshes)), window_size=(width * len(meshes), height),
                         border=False)
    plotter.set_background("white")
    _smooth(plotter)
    plotter.suppress_rendering = True  # render once, for the screenshot
    for column, (index, mesh) in enumerate(zip(indices, meshes)):
        plotter.subplot(0, column)
        _draw(plotter, mesh, spec, limits, _frame_title(frames, index), scalar_bar=True,
              subdivision=STILL_SUBDIVISION)
        _frame_camera(plotter, bounds, width / height)
    plotter.suppress_rendering = False
    plotter.render()
    out = pathlib.Path(out) if out is not None else run_folder.RunFolder(folder).path / f"render_{field}.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    plotter.screenshot(str(out))
    plotter.close()
    return out


def render_movie(folder: str | pathlib.Path, out: str | pathlib.Path, field: str = "horizontal_displacement",
                 width: int = 640, frame_duration_ms: int = 100) -> tuple[pathlib.Path, int]:
    """An animated GIF of the whole densification: one GIF frame per frame of ``fields.xdmf``, on
    one colour scale and one fixed view. Returns the path and the number of frames written."""
    from PIL import Image

    pv = _pyvista()
    spec = _field(field)
    frames = read_frames(folder)
    meshes = [frames.mesh(k) for k in range(len(frames.times))]
    limits = _limits(meshes, spec)
    bounds = _union_bounds(meshes)
    size = _panel_size(bounds, width)
    plotter = pv.Plotter(off_screen=True, window_size=size)
    plotter.set_background("white")
    _smooth(plotter)
    images = []
    progress = Progress(len(meshes), label="render", interval_s=10.0, comm=MPI.COMM_SELF)
    edges = None
    for index, mesh in enumerate(meshes):
        progress.update(index, f"frame {index + 1} of {len(meshes)}")
        # one render per frame, for the screenshot (pyvista would render at every actor added)
        plotter.suppress_rendering = True
        plotter.clear()
        edges = _draw(plotter, mesh, spec, limits, _frame_title(frames, index), scalar_bar=True,
                      subdivision=MOVIE_SUBDIVISION, edges=edges)
        _frame_camera(plotter, bounds, size[0] / size[1])
        plotter.suppress_rendering = False
        plotter.render()
        images.append(Image.fromarray(plotter.screenshot(return_img=True)))
    plotter.close()
    progress.update(len(meshes), "frames rendered")
    out = pathlib.Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    # one palette for all frames keeps the colours steady; no frame is merged with its neighbour
    palette = images[len(images) // 2].quantize(colors=255, method=Image.Quantize.MEDIANCUT)
    quantized = [image.quantize(palette=palette, dither=Image.Dither.NONE) for image in images]
    quantized[0].save(out, save_all=True, append_images=quantized[1:], duration=frame_duration_ms, loop=0,
                      optimize=False, disposal=1)
    return out, len(quantized)


def _environment_without_mpi() -> dict[str, str]:
    """This process's environment minus what makes a Python started from an MPI rank join the MPI
    job (Open MPI's and PMIx's variables); the permission to run as root is kept."""
    keep = ("OMPI_ALLOW_RUN_AS_ROOT", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM")
    return {key: value for key, value in os.environ.items()
            if key in keep or not key.startswith(("OMPI_", "PMIX_", "PMI_", "OPAL_", "PRTE_"))}


def render_in_subprocess(folder: str | pathlib.Path, strains, out: str | pathlib.Path,
                         field: str = "horizontal_displacement", timeout_s: float = 900.0) -> pathlib.Path:
    """:func:`render_stills` in a fresh Python (``python -m dolfdens render``), for callers whose
    process holds gmsh or FEniCSx (see the module's note). Raises RuntimeError with the child's
    last lines of output when it fails."""
    command = [sys.executable, "-m", "dolfdens", "render", str(folder), "--field", field, "--out", str(out),
               "--strains", *[repr(float(s)) for s in strains]]
    result = subprocess.run(command, capture_output=True, text=True, timeout=timeout_s, env=_environment_without_mpi())
    if result.returncode != 0:
        tail = "\n".join((result.stderr or result.stdout).strip().splitlines()[-5:])
        raise RuntimeError(f"dolfdens render exited with status {result.returncode}: {tail}")
    return pathlib.Path(out)
