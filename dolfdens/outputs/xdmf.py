"""A time series of deformed shapes for ParaView: XDMF + HDF5 with the geometry of every frame.

dolfinx's XDMF writer keeps one mesh and attaches the displacement, so ParaView needs a Warp By
Vector filter to show the folds. This writer stores, for each output frame, the *deformed*
positions of the 6-node triangles (topology written once), so opening ``fields.xdmf`` shows the
folding directly; the displacement, its horizontal component, a stress measure and the tracheid
of each cell come with it. Data are gathered to rank 0, which writes the files (the meshes of a
tissue section are small enough).

Units: µm, MPa.
"""
from __future__ import annotations

import pathlib

import h5py
import numpy as np
from mpi4py import MPI

from dolfdens import _compat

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
        index_map = V.dofmap.index_map
        self.n_owned_nodes = index_map.size_local
        self.n_cells = V.mesh.topology.index_map(2).size_local
        self._owned_global = index_map.local_to_global(np.arange(self.n_owned_nodes, dtype=np.int32))
        cells = _compat.dofmap_array(V)[: self.n_cells]
        cells_global = index_map.local_to_global(cells.ravel().astype(np.int32)).reshape(-1, 6)[:, _TO_XDMF]
        self.n_nodes = self.comm.allreduce(self.n_owned_nodes, op=MPI.SUM)
        self.reference = V.tabulate_dof_coordinates()[: self.n_owned_nodes, :2]
        topology = self._gather_rows(cells_global.astype(np.int64))
        reference = self._gather_nodes(self.reference)
        fields = {name: self._gather_rows(np.asarray(values[: self.n_cells])) for name, values in (cell_fields or {}).items()}
        self.frames: list[tuple[float, str]] = []
        self.cell_field_names = list(fields)
        self.topology = topology  # rank 0 only (XDMF node order)
        self.reference_global = reference
        if self.comm.rank == 0 and resume_time is not None and self.h5_path.is_file():
            with h5py.File(self.h5_path, "a") as h5:
                for name in sorted(k for k in h5 if k.startswith("frame")):
                    t = float(h5[name].attrs["time"])
                    if t <= resume_time * (1 + 1e-12):
                        self.frames.append((t, name))
                    else:
                        del h5[name]
        elif self.comm.rank == 0:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with h5py.File(self.h5_path, "w") as h5:
                h5.create_dataset("topology", data=topology)
                h5.create_dataset("reference", data=reference)
                for name, values in fields.items():
                    h5.create_dataset(f"cells/{name}", data=values)
        self.n_cells_global = self.comm.allreduce(self.n_cells, op=MPI.SUM)

    def _gather_rows(self, rows: np.ndarray) -> np.ndarray | None:
        gathered = self.comm.gather(rows, root=0)
        return np.concatenate(gathered) if self.comm.rank == 0 else None

    def _gather_nodes(self, values: np.ndarray) -> np.ndarray | None:
        """Owned node values (n_owned, k) → global node order on rank 0."""
        values = np.asarray(values)
        gathered = self.comm.gather((self._owned_global, values), root=0)
        if self.comm.rank != 0:
            return None
        out = np.zeros((self.n_nodes,) + values.shape[1:], dtype=values.dtype)
        for index, block in gathered:
            out[index] = block
        return out

    def gather(self, displacement: np.ndarray) -> tuple[np.ndarray, np.ndarray] | tuple[None, None]:
        """(deformed positions, displacement) of all nodes in global order, on rank 0 (None elsewhere)."""
        u = self._gather_nodes(np.asarray(displacement).reshape(-1, 2)[: self.n_owned_nodes])
        if self.comm.rank != 0:
            return None, None
        return self.reference_global + u, u

    def write(self, time: float, displacement: np.ndarray, cell_stress: np.ndarray | None = None,
              extra_node_fields: dict[str, np.ndarray] | None = None,
              cell_tensors: dict[str, np.ndarray] | None = None) -> None:
        """Add a frame at ``time`` (s): displacement (local nodes, 2), an optional stress per cell,
        nodal scalars, and symmetric in-plane tensors per cell (name → (local cells, 3) as
        [11, 22, 12]; written as full 3 × 3 tensors, row by row, with the out-of-plane entries zero,
        as plane strain has them for a strain).

        Not as XDMF's symmetric Tensor6: ParaView's readers disagree on its order — its XDMF Reader
        (VTK's vtkXdmfReader) takes the six values as xx, xy, xz, yy, yz, zz, its Xdmf3 readers pass
        them on as VTK's xx, yy, zz, xy, yz, xz (checked with ParaView 5.11 and VTK 9.7) — so one
        of them would swap the components; a full tensor reads the same in both."""
        u = self._gather_nodes(np.asarray(displacement).reshape(-1, 2)[: self.n_owned_nodes])
        stress = self._gather_rows(np.asarray(cell_stress)[: self.n_cells]) if cell_stress is not None else None
        tensors = {name: self._gather_rows(np.asarray(v)[: self.n_cells]) for name, v in (cell_tensors or {}).items()}
        extra = {name: self._gather_nodes(np.asarray(v)[: self.n_owned_nodes]) for name, v in (extra_node_fields or {}).items()}
        name = f"frame{len(self.frames):05d}"
        self.frames.append((float(time), name))
        self.frames = self.comm.bcast(self.frames, root=0)
        if self.comm.rank == 0:
            with h5py.File(self.h5_path, "a") as h5:
                group = h5.create_group(name)
                group.attrs["time"] = float(time)
                reference = h5["reference"][()]
                positions = np.column_stack([reference + u, np.zeros(self.n_nodes)])
                group.create_dataset("geometry", data=positions)
                group.create_dataset("displacement", data=np.column_stack([u, np.zeros(self.n_nodes)]))
                group.create_dataset("horizontal_displacement", data=u[:, 0])
                if stress is not None:
                    group.create_dataset("stress", data=stress)
                for key, values in extra.items():
                    group.create_dataset(key, data=values)
                for key, values in tensors.items():
                    full = np.zeros((len(values), 9))  # xx xy xz, yx yy yz, zx zy zz
                    full[:, 0], full[:, 4] = values[:, 0], values[:, 1]
                    full[:, 1] = full[:, 3] = values[:, 2]
                    group.create_dataset(key, data=full)
            self._write_xdmf(stress is not None, list(extra), list(tensors))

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
