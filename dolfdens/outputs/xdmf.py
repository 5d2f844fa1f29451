"""A time series of deformed shapes for ParaView: XDMF + HDF5 with the geometry of every frame.

dolfinx's XDMF writer keeps one mesh and attaches the displacement, so ParaView needs a Warp By
Vector filter to show the folds. This writer stores, for each output frame, the *deformed*
positions of the 6-node triangles (topology written once), so opening ``fields.xdmf`` shows the
folding directly; the displacement, its horizontal component, a stress measure and the tracheid
of each cell come with it.

Under MPI no rank gathers the section: the owned nodes and cells of a rank are contiguous ranges
of the global numbering (dolfinx's index maps), so each rank writes its own rows of every dataset
— rank 0 creates them, the others follow in rank order (Debian's h5py is built without MPI, so
one file is written by one rank at a time; the memory and the messages of a rank scale with its
part). Rank 0 writes the small XDMF text.

Units: µm, MPa.
"""
from __future__ import annotations

import pathlib

import h5py
import numpy as np
from mpi4py import MPI

from dolfdens import _compat

#: Message tag of the turn a rank passes on to the next when it has written its rows.
_TURN_TAG = 7311
#: DOLFINx 6-node triangle order (v0 v1 v2, mid-sides of (1,2), (0,2), (0,1)) → VTK/XDMF Triangle_6.
_TO_XDMF = np.array([0, 1, 2, 5, 3, 4])


class DeformedSeries:
    """Write frames of (deformed positions, nodal and cell fields) to ``PATH.xdmf`` + ``PATH.h5``.

    Parameters
    ----------
    path
        ``fields.xdmf``; the data go to the ``.h5`` next to it.
    V
        P2 vector displacement space (its nodes are the 6 nodes of the triangles).
    cell_fields
        Constant per-cell integer fields (name → values per local cell), e.g. the tracheid id.
    resume_time
        Continue an existing series: keep its frames up to this time (s), drop later ones.
    """

    def __init__(self, path: str | pathlib.Path, V, cell_fields: dict[str, np.ndarray] | None = None,
                 resume_time: float | None = None):
        self.path = pathlib.Path(path)
        self.h5_path = self.path.with_suffix(".h5")
        self.comm = V.mesh.comm
        # held because ``comm`` is the mesh's communicator, which the mesh frees with itself: a
        # series that outlived its mesh would call MPI on a freed communicator (a crash, not an error)
        self._space = V
        index_map = V.dofmap.index_map
        cell_map = V.mesh.topology.index_map(2)
        self.n_owned_nodes = index_map.size_local
        self.n_cells = cell_map.size_local
        self.n_nodes = index_map.size_global
        self.n_cells_global = cell_map.size_global
        #: this rank's rows [start, stop) of the node and the cell datasets
        self.node_rows = slice(*(int(i) for i in index_map.local_range))
        self.cell_rows = slice(*(int(i) for i in cell_map.local_range))
        owned_global = index_map.local_to_global(np.arange(self.n_owned_nodes, dtype=np.int32))
        if not np.array_equal(owned_global, np.arange(self.node_rows.start, self.node_rows.stop)):
            raise RuntimeError("the owned nodes of a rank are not a contiguous range of the global numbering")
        cells = _compat.dofmap_array(V)[: self.n_cells]
        topology = index_map.local_to_global(cells.ravel().astype(np.int32)).reshape(-1, 6)[:, _TO_XDMF]
        self.reference = V.tabulate_dof_coordinates()[: self.n_owned_nodes, :2].copy()
        fields = {name: np.asarray(values[: self.n_cells]) for name, values in (cell_fields or {}).items()}
        self.cell_field_names = list(fields)
        self.frames: list[tuple[float, str]] = []
        if resume_time is not None:  # continue the series of the file, if there is one
            frames = None
            if self.comm.rank == 0 and self.h5_path.is_file():
                frames = []
                with h5py.File(self.h5_path, "a") as h5:
                    for name in sorted(k for k in h5 if k.startswith("frame")):
                        t = float(h5[name].attrs["time"])
                        if t <= resume_time * (1 + 1e-12):
                            frames.append((t, name))
                        else:
                            del h5[name]
            frames = self.comm.bcast(frames, root=0)
            if frames is not None:
                self.frames = frames
                return
        if self.comm.rank == 0:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        self._in_turn("w", lambda h5: self._write_rows(h5, {
            "topology": (topology.astype(np.int64), self.cell_rows, self.n_cells_global),
            "reference": (self.reference, self.node_rows, self.n_nodes),
            **{f"cells/{name}": (values, self.cell_rows, self.n_cells_global) for name, values in fields.items()}}))

    def _in_turn(self, mode: str, write) -> None:
        """Open ``fields.h5`` on each rank in turn (rank 0 with ``mode``, the others appending) and
        call ``write(h5)``: one writer at a time, none holding more than its own rows. Collective."""
        comm = self.comm
        failure = comm.recv(source=comm.rank - 1, tag=_TURN_TAG) if comm.rank > 0 else None
        if failure is None:  # a rank before this one failed: pass its failure on, write nothing
            try:
                with h5py.File(self.h5_path, mode if comm.rank == 0 else "a") as h5:
                    write(h5)
            except OSError as error:  # a full disk or a lost folder: every rank must hear of it
                failure = f"rank {comm.rank} could not write {self.h5_path}: {error}"
        if comm.rank < comm.size - 1:
            comm.send(failure, dest=comm.rank + 1, tag=_TURN_TAG)
        # the last rank knows whether every rank wrote (a failure is passed on down the line)
        failure = comm.bcast(failure if comm.rank == comm.size - 1 else None, root=comm.size - 1)
        if failure is not None:
            raise OSError(failure)

    def _write_rows(self, h5, datasets: dict[str, tuple[np.ndarray, slice, int]]) -> None:
        """Write this rank's ``rows`` of each dataset (``name → (values, rows, total rows)``); the first
        writer creates them."""
        for name, (values, rows, total) in datasets.items():
            values = np.asarray(values)
            if name not in h5:
                h5.create_dataset(name, shape=(total,) + values.shape[1:], dtype=values.dtype)
            h5[name][rows] = values

    def write(self, time: float, displacement: np.ndarray, cell_stress: np.ndarray | None = None,
              extra_node_fields: dict[str, np.ndarray] | None = None,
              cell_tensors: dict[str, np.ndarray] | None = None) -> None:
        """Add a frame at ``time`` (s): displacement (local nodes, 2), an optional stress per cell,
        nodal scalars, and symmetric in-plane tensors per cell (name → (local cells, 3) as
        [11, 22, 12]; written as full 3 × 3 tensors, row by row, with the out-of-plane entries zero,
        as plane strain has them for a strain). Collective.

        Not as XDMF's symmetric Tensor6: ParaView's readers disagree on its order — its XDMF Reader
        (VTK's vtkXdmfReader) takes the six values as xx, xy, xz, yy, yz, zz, its Xdmf3 readers pass
        them on as VTK's xx, yy, zz, xy, yz, xz (checked with ParaView 5.11 and VTK 9.7) — so one
        of them would swap the components; a full tensor reads the same in both."""
        u = np.asarray(displacement).reshape(-1, 2)[: self.n_owned_nodes]
        zeros = np.zeros((self.n_owned_nodes, 1))
        name = f"frame{len(self.frames):05d}"
        nodes, cells = (self.node_rows, self.n_nodes), (self.cell_rows, self.n_cells_global)
        datasets = {f"{name}/geometry": (np.hstack([self.reference + u, zeros]), *nodes),
                    f"{name}/displacement": (np.hstack([u, zeros]), *nodes),
                    f"{name}/horizontal_displacement": (u[:, 0].copy(), *nodes)}
        if cell_stress is not None:
            datasets[f"{name}/stress"] = (np.asarray(cell_stress)[: self.n_cells], *cells)
        for key, values in (extra_node_fields or {}).items():
            datasets[f"{name}/{key}"] = (np.asarray(values)[: self.n_owned_nodes], *nodes)
        for key, values in (cell_tensors or {}).items():
            values = np.asarray(values)[: self.n_cells]
            full = np.zeros((len(values), 9))  # xx xy xz, yx yy yz, zx zy zz
            full[:, 0], full[:, 4] = values[:, 0], values[:, 1]
            full[:, 1] = full[:, 3] = values[:, 2]
            datasets[f"{name}/{key}"] = (full, *cells)

        def write_frame(h5):
            if name not in h5:
                h5.create_group(name).attrs["time"] = float(time)
            self._write_rows(h5, datasets)

        self._in_turn("a", write_frame)
        self.frames.append((float(time), name))
        if self.comm.rank == 0:
            self._write_xdmf(cell_stress is not None, list(extra_node_fields or {}), list(cell_tensors or {}))

    def _write_xdmf(self, has_stress: bool, extra: list[str], tensors: list[str] = ()) -> None:
        h5 = self.h5_path.name
        n, m = self.n_nodes, self.n_cells_global
        grids = []
        for time, name in self.frames:
            attributes = [
                f'<Attribute Name="displacement" AttributeType="Vector" Center="Node"><DataItem Dimensions="{n} 3" '
                f'Format="HDF" NumberType="Float" Precision="8">{h5}:/{name}/displacement</DataItem></Attribute>',
                f'<Attribute Name="horizontal displacement" AttributeType="Scalar" Center="Node"><DataItem '
                f'Dimensions="{n}" Format="HDF" NumberType="Float" Precision="8">{h5}:/{name}/horizontal_displacement'
                f'</DataItem></Attribute>']
            if has_stress:
                attributes.append(
                    f'<Attribute Name="von Mises stress (MPa, in-plane)" AttributeType="Scalar" Center="Cell"><DataItem '
                    f'Dimensions="{m}" Format="HDF" NumberType="Float" Precision="8">{h5}:/{name}/stress</DataItem></Attribute>')
            for key in extra:
                attributes.append(
                    f'<Attribute Name="{key}" AttributeType="Scalar" Center="Node"><DataItem Dimensions="{n}" '
                    f'Format="HDF" NumberType="Float" Precision="8">{h5}:/{name}/{key}</DataItem></Attribute>')
            for key in tensors:
                attributes.append(
                    f'<Attribute Name="{key}" AttributeType="Tensor" Center="Cell"><DataItem Dimensions="{m} 9" '
                    f'Format="HDF" NumberType="Float" Precision="8">{h5}:/{name}/{key}</DataItem></Attribute>')
            for key in self.cell_field_names:
                attributes.append(
                    f'<Attribute Name="{key}" AttributeType="Scalar" Center="Cell"><DataItem Dimensions="{m}" '
                    f'Format="HDF" NumberType="Int" Precision="8">{h5}:/cells/{key}</DataItem></Attribute>')
            grids.append(
                f'<Grid Name="{name}" GridType="Uniform"><Time Value="{time!r}"/>'
                f'<Topology TopologyType="Triangle_6" NumberOfElements="{m}"><DataItem Dimensions="{m} 6" '
                f'Format="HDF" NumberType="Int" Precision="8">{h5}:/topology</DataItem></Topology>'
                f'<Geometry GeometryType="XYZ"><DataItem Dimensions="{n} 3" Format="HDF" NumberType="Float" '
                f'Precision="8">{h5}:/{name}/geometry</DataItem></Geometry>' + "".join(attributes) + "</Grid>")
        text = ('<?xml version="1.0"?>\n<Xdmf Version="3.0"><Domain>'
                '<Grid Name="deformed section" GridType="Collection" CollectionType="Temporal">'
                + "\n".join(grids) + "</Grid></Domain></Xdmf>\n")
        self.path.write_text(text)
