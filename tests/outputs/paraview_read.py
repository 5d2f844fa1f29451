"""Read a run's fields.xdmf with ParaView's own readers (run by ``pvpython``, not by pytest).

``pvpython paraview_read.py FIELDS.xdmf OUT.npz READER`` opens the file with READER (Xdmf3ReaderS or
Xdmf3ReaderT, the two XDMF 3 readers ParaView offers for it), and for every time step
stores the point coordinates, the point and cell arrays and the cell types in OUT.npz, as ParaView
delivers them to a filter — what a user sees in the pipeline browser.
"""
import json
import sys

import numpy as np
from paraview import servermanager, simple
from vtkmodules.numpy_interface import dataset_adapter

path, out, reader_name = sys.argv[1:4]
reader = getattr(simple, reader_name)(FileName=[path])
reader.UpdatePipelineInformation()
times = [float(t) for t in reader.TimestepValues]
arrays = {"times": np.array(times)}
names = {}
for k, time in enumerate(times):
    reader.UpdatePipeline(time)
    data = servermanager.Fetch(reader)
    if data.IsA("vtkMultiBlockDataSet"):
        data = data.GetBlock(0)
    wrapped = dataset_adapter.WrapDataObject(data)
    # copies: the arrays are views of VTK memory that the next time step frees
    arrays[f"points_{k}"] = np.array(wrapped.Points, copy=True)
    arrays[f"cell_types_{k}"] = np.array([data.GetCellType(c) for c in range(data.GetNumberOfCells())])
    for kind, collection in (("point", wrapped.PointData), ("cell", wrapped.CellData)):
        for name in collection.keys():
            arrays[f"{kind}:{name}:{k}"] = np.array(collection[name], copy=True)
            names.setdefault(kind, []).append(name) if k == 0 else None
np.savez(out, **arrays)
print(json.dumps({"times": len(times), "names": names}))
