"""fields.xdmf is one mesh with every field and a time series: what ParaView's default
reader shows as one dataset (tested with pvpython where python3-paraview is installed)."""
import shutil
import subprocess
import textwrap
import xml.etree.ElementTree as ET

import h5py
import pytest

from hopper_fenicsx import load_scene, run_scene

NAMES = {"velocity", "stress_xx", "stress_yy", "stress_zz", "stress_xy", "mean_pressure",
         "viscous_stress_xx", "viscous_stress_yy", "viscous_stress_zz", "viscous_stress_xy",
         "yielded", "equivalent_plastic_strain"}


@pytest.fixture(scope="module")
def discharge(shared_dir, comm):
    scene = load_scene("discharge", ["time.t_end=0.02", "output.times=[0.01]",
                                     "output.figures=false"])
    return run_scene(scene, shared_dir / "xdmf", comm, quiet=True).directory


@pytest.mark.parallel
def test_one_temporal_grid_carries_the_mesh_and_every_field(discharge, comm):
    if comm.rank != 0:
        return
    domain = ET.parse(discharge / "fields.xdmf").getroot().find("Domain")
    (series,) = domain.findall("Grid")
    assert series.get("CollectionType") == "Temporal"
    grids = series.findall("Grid")
    assert [float(g.find("Time").get("Value")) for g in grids] == [0.0, 0.01, 0.02]
    with h5py.File(discharge / "fields" / "fields.h5") as h5:
        for grid in grids:
            assert grid.find("Topology") is not None and grid.find("Geometry") is not None
            assert {a.get("Name") for a in grid.findall("Attribute")} == NAMES
            for item in grid.iter("DataItem"):  # every reference resolves to a dataset
                file, dataset = item.text.strip().split(":")
                assert file == "fields/fields.h5" and dataset in h5


PARAVIEW = textwrap.dedent("""
    import sys
    from paraview.simple import OpenDataFile, UpdatePipeline, servermanager
    reader = OpenDataFile(sys.argv[1])
    times = list(reader.TimestepValues)
    UpdatePipeline(times[-1], reader)
    data = servermanager.Fetch(reader)
    cells = data.GetCellData()
    names = [cells.GetArrayName(i) for i in range(cells.GetNumberOfArrays())]
    names += [data.GetPointData().GetArrayName(i)
              for i in range(data.GetPointData().GetNumberOfArrays())]
    print(data.GetClassName(), len(times), data.GetNumberOfCells(), ",".join(sorted(names)))
""")


def test_paraview_default_reader_shows_one_mesh(discharge, tmp_path, comm):
    if comm.size > 1:
        pytest.skip("runs its own process")
    if not (shutil.which("pvpython") and shutil.which("xvfb-run")):
        pytest.skip("python3-paraview (pvpython) and xvfb are not installed")
    script = tmp_path / "read.py"
    script.write_text(PARAVIEW)
    done = subprocess.run(["xvfb-run", "-a", "pvpython", str(script),
                           str(discharge / "fields.xdmf")],
                          capture_output=True, text=True, timeout=300)
    line = done.stdout.strip().splitlines()[-1]
    kind, times, cells, names = line.split()
    assert kind == "vtkUnstructuredGrid"  # not a multiblock of one grid per field
    assert int(times) == 3 and int(cells) > 2000
    assert set(names.split(",")) == NAMES
