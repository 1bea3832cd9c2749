"""Render one field of a run's fields.xdmf to PNG with ParaView, headless.

    xvfb-run -a pvbatch docs/render_xdmf.py results/fill/fields.xdmf yielded docs/figures/fill_yielded.png

Needs Debian's python3-paraview and xvfb (not part of `make deps`: viewing only).
Takes the last time in the file. dolfinx writes each field as its own temporal grid; the
"Xdmf3 Reader T" merges them (the one to pick when ParaView asks which reader to use).
"""
import sys

from paraview.simple import (ColorBy, GetActiveViewOrCreate, GetColorTransferFunction,
                             GetScalarBar, Render, ResetCamera, SaveScreenshot, Show,
                             UpdatePipeline, Xdmf3ReaderT)

path, field, target = sys.argv[1:4]
reader = Xdmf3ReaderT(FileName=[path])
times = list(reader.TimestepValues) if hasattr(reader.TimestepValues, "__len__") \
    else [reader.TimestepValues]
time = float(times[-1]) if times else 0.0
UpdatePipeline(time=time, proxy=reader)
view = GetActiveViewOrCreate("RenderView")
view.ViewSize = [700, 1100]
view.ViewTime = time
view.OrientationAxesVisibility = 0
display = Show(reader, view)
ColorBy(display, ("CELLS", field))
display.RescaleTransferFunctionToDataRange(True, False)
lut = GetColorTransferFunction(field)
bar = GetScalarBar(lut, view)
bar.Title = f"{field} (t = {time:g} s)"
bar.ComponentTitle = ""
display.SetScalarBarVisibility(view, True)
view.CameraPosition = [0, 1.35, 6]
view.CameraFocalPoint = [0, 1.35, 0]
view.CameraViewUp = [0, 1, 0]
ResetCamera()
Render(view)
SaveScreenshot(target, view, ImageResolution=[700, 1100])
