"""Render one field of a 3-D run's fields.xdmf to PNG with ParaView, headless: the silo cut
open along the x-z plane (the front half, y < 0, taken away) and seen from the front, a
little from above, so that the field shows on the cut and on the walls behind it.

    xvfb-run -a pvbatch docs/render_xdmf_3d.py RUN/fields.xdmf mean_pressure docs/figures/x.png

Needs Debian's python3-paraview and xvfb (viewing only). Takes the last time in the file.
"""
import sys

from paraview.simple import (Clip, ColorBy, GetActiveViewOrCreate, GetColorTransferFunction,
                             GetScalarBar, Render, ResetCamera, SaveScreenshot, Show,
                             UpdatePipeline, Xdmf3ReaderT)

path, field, target = sys.argv[1:4]
reader = Xdmf3ReaderT(FileName=[path])
times = list(reader.TimestepValues) if hasattr(reader.TimestepValues, "__len__") \
    else [reader.TimestepValues]
time = float(times[-1]) if times else 0.0
UpdatePipeline(time=time, proxy=reader)
cut = Clip(Input=reader)
cut.ClipType = "Plane"
cut.ClipType.Origin = [0.0, 0.0, 0.0]
cut.ClipType.Normal = [0.0, -1.0, 0.0]  # keeps y >= 0, the back half
cut.Crinkleclip = 0
view = GetActiveViewOrCreate("RenderView")
view.ViewSize = [800, 1100]
view.ViewTime = time
view.OrientationAxesVisibility = 1
display = Show(cut, view)
association = "POINTS" if field in reader.PointData.keys() else "CELLS"
ColorBy(display, (association, field))
display.RescaleTransferFunctionToDataRange(True, False)
lut = GetColorTransferFunction(field)
bar = GetScalarBar(lut, view)
bar.Title = f"{field} (t = {time:g} s)"
bar.ComponentTitle = ""
display.SetScalarBarVisibility(view, True)
view.CameraPosition = [0.9, -4.5, 2.6]
view.CameraFocalPoint = [0.0, 0.0, 1.3]
view.CameraViewUp = [0.0, 0.0, 1.0]
ResetCamera()
Render(view)
SaveScreenshot(target, view, ImageResolution=[800, 1100])
