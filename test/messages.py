"""ROS message builders for the tests: OccupancyGrid, PointCloud2, PoseStamped, Marker.

One copy of each for every test module, so that a fix to a builder reaches every test.
Defaults are the plain ones (1 m cells from the origin, frame ``map``, no rotation);
``DEFAULT_MAP`` gives the geometry of the default world as a map.
"""

from geometry_msgs.msg import Point, PoseStamped, Quaternion
from nav_msgs.msg import OccupancyGrid
import numpy as np
from sensor_msgs.msg import PointCloud2, PointField
from visualization_msgs.msg import Marker

IDENTITY = (0.0, 0.0, 0.0, 1.0)
# The default world (config/worlds/paper_city.yaml) as a map: 24 x 52 cells from (-2, -6).
DEFAULT_MAP = dict(resolution=0.5, origin=(-2.0, -6.0))


def _quaternion(q):
    return Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))


def grid(values, width, height, *, resolution=1.0, origin=(0.0, 0.0), frame='map'):
    """Build an OccupancyGrid of ``width`` x ``height`` cells, ``values`` row after row."""
    msg = OccupancyGrid()
    msg.header.frame_id = frame
    msg.info.width, msg.info.height, msg.info.resolution = width, height, resolution
    msg.info.origin.position.x, msg.info.origin.position.y = origin
    msg.info.origin.orientation.w = 1.0
    msg.data = np.asarray(values, dtype=np.int8).tobytes()
    return msg


def wall_grid(**kw):
    """Build the default world's map with a wall at y in [5, 6) for x < 7."""
    values = np.zeros((52, 24), np.int8)
    values[22:24, 0:18] = 100
    return grid(values.ravel(), 24, 52, **{**DEFAULT_MAP, **kw})


def cloud(points, *, dtype='<f4', point_step=None, offsets=(0, None, None), height=1,
          row_pad=0, bigendian=False, frame='map', datatype=None):
    """Build a PointCloud2 of ``points`` (N, 3) with a chosen layout.

    Parameters
    ----------
    points : array_like
        The points, N x 3 (reshaped), N a multiple of ``height``.
    dtype : str
        Numpy type of each coordinate; its size picks FLOAT32 or FLOAT64.
    point_step : int, optional
        Bytes per point; by default just past the last coordinate.
    offsets : tuple
        Byte offsets of x, y and z; a None follows the previous coordinate.
    height : int
        Rows of the cloud.
    row_pad : int
        Bytes of padding (0xAB) at the end of each row.
    bigendian : bool
        The message's ``is_bigendian`` (``dtype`` says the real byte order).
    frame : str
        The header's frame_id.
    datatype : int, optional
        The PointField datatype of all three fields, instead of the one of ``dtype``.

    Returns
    -------
    sensor_msgs.msg.PointCloud2
        The cloud.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    item = np.dtype(dtype).itemsize
    offs = [offsets[0], offsets[1] if offsets[1] is not None else offsets[0] + item,
            offsets[2] if offsets[2] is not None else offsets[0] + 2 * item]
    step = point_step or (max(offs) + item)
    width = len(points) // height
    rec = np.zeros(len(points), dtype=np.dtype({'names': ['x', 'y', 'z'],
                                                'formats': [dtype] * 3, 'offsets': offs,
                                                'itemsize': step}))
    rec['x'], rec['y'], rec['z'] = points.T
    rows = np.frombuffer(rec.tobytes(), np.uint8).reshape(height, width * step)
    rows = np.hstack([rows, np.full((height, row_pad), 0xAB, np.uint8)])
    msg = PointCloud2()
    msg.header.frame_id = frame
    msg.height, msg.width = height, width
    dt = datatype or (PointField.FLOAT32 if item == 4 else PointField.FLOAT64)
    msg.fields = [PointField(name=n, offset=o, datatype=dt, count=1)
                  for n, o in zip('xyz', offs)]
    msg.is_bigendian = bigendian
    msg.point_step = step
    msg.row_step = width * step + row_pad
    msg.data = rows.tobytes()
    return msg


def wall_points():
    """Return points 0.25 m apart filling a wall at y in [5, 6) for x < 7, z < 6."""
    xs, ys, zs = np.meshgrid(np.arange(-2.0, 7.0, 0.25), np.arange(5.0, 6.0, 0.25),
                             np.arange(0.0, 6.0, 0.25), indexing='ij')
    return np.stack([xs.ravel(), ys.ravel(), zs.ravel()], axis=1)


def pose(point, *, frame='map', q=IDENTITY, stamp=None):
    """Build a PoseStamped at ``point`` (2 or 3 coordinates, z 0 if absent)."""
    msg = PoseStamped()
    msg.header.frame_id = frame
    if stamp is not None:
        msg.header.stamp = stamp
    p = [float(v) for v in point] + [0.0] * (3 - len(point))
    msg.pose.position = Point(x=p[0], y=p[1], z=p[2])
    msg.pose.orientation = _quaternion(q)
    return msg


def cube(ns, mid, centre, size, *, q=IDENTITY, action=Marker.ADD, mtype=Marker.CUBE,
         frame='map'):
    """Build a Marker (a CUBE unless ``mtype`` says otherwise) keyed ``(ns, mid)``."""
    m = Marker(ns=ns, id=mid, type=mtype, action=action)
    m.header.frame_id = frame
    m.pose.position = Point(x=float(centre[0]), y=float(centre[1]), z=float(centre[2]))
    m.pose.orientation = _quaternion(q)
    m.scale.x, m.scale.y, m.scale.z = (float(v) for v in size)
    return m
