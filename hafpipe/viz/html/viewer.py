"""A small interactive 3D point view for a self-contained page: inline JS on a canvas.

No library: the points (a few thousand, as JSON in the page) are rotated
(drag: yaw and pitch), zoomed (wheel) and drawn back to front as squares in
their plane's colour, with an orthographic projection. The start view looks
from camera 1 turned a little, so that the depth shows. Once drawn, the
canvas carries ``data-drawn="<points>"`` (what a headless browser test checks).
"""
from __future__ import annotations

from ..colors import plane_color_rgb
from .page import esc, json_script

#: The viewer: reads #scene-data ({xyz: [[x,y,z]…], labels: […], colors: {id: css}}).
VIEWER_JS = r"""
(function () {
  var c = document.getElementById("scene3d"), src = document.getElementById("scene-data");
  if (!c || !src) return;
  var d = JSON.parse(src.textContent), g = c.getContext("2d");
  var yaw = 0.35, pitch = 0.2, zoom = 1, drag = null;
  function draw() {
    var w = c.width, h = c.height, s = zoom * Math.min(w, h) / 2.4;
    var cy = Math.cos(yaw), sy = Math.sin(yaw), cp = Math.cos(pitch), sp = Math.sin(pitch);
    var q = d.xyz.map(function (p, i) {
      var x = cy * p[0] - sy * p[2], z = sy * p[0] + cy * p[2];   /* yaw about y */
      var y = cp * p[1] - sp * z, depth = sp * p[1] + cp * z;     /* pitch about x */
      return [depth, w / 2 + s * x, h / 2 + s * y, d.labels[i]];
    });
    q.sort(function (a, b) { return b[0] - a[0]; });              /* far first */
    g.fillStyle = "#fff"; g.fillRect(0, 0, w, h);
    q.forEach(function (p) { g.fillStyle = d.colors[p[3]]; g.fillRect(p[1] - 1.5, p[2] - 1.5, 3, 3); });
    c.setAttribute("data-drawn", String(q.length));
  }
  c.addEventListener("pointerdown", function (e) {
    drag = {x: e.clientX, y: e.clientY, yaw: yaw, pitch: pitch}; c.setPointerCapture(e.pointerId);
  });
  c.addEventListener("pointermove", function (e) {
    if (!drag) return;
    yaw = drag.yaw + (e.clientX - drag.x) * 0.01;
    pitch = Math.max(-1.55, Math.min(1.55, drag.pitch - (e.clientY - drag.y) * 0.01));
    draw();
  });
  c.addEventListener("pointerup", function () { drag = null; });
  c.addEventListener("wheel", function (e) {
    e.preventDefault(); zoom = Math.max(0.1, Math.min(20, zoom * Math.exp(-e.deltaY * 0.001))); draw();
  }, {passive: false});
  draw();
})();
"""


def viewer_block(scene: dict, width: int = 600, height: int = 450) -> str:
    """The canvas and its data for ``scene`` (``{"xyz", "labels"}``,
    :func:`hafpipe.stages.report.scene_points`)."""
    colors = {str(k): "rgb(%d,%d,%d)" % plane_color_rgb(k) for k in sorted(set(scene["labels"]))}
    data = {"xyz": scene["xyz"], "labels": scene["labels"], "colors": colors}
    return (f'<canvas id="scene3d" width="{int(width)}" height="{int(height)}" '
            f'aria-label="{esc("3D view of the plane points")}"></canvas>\n'
            + json_script("scene-data", data))
