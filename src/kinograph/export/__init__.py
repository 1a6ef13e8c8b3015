"""Export of a learned :class:`~kinograph.types.KinematicGraph`: graph JSON and URDF."""

from kinograph.export.graph_json import graph_to_json, write_graph_json
from kinograph.export.urdf import graph_to_urdf, link_frames, write_urdf

__all__ = ["graph_to_json", "write_graph_json", "graph_to_urdf", "link_frames", "write_urdf"]
