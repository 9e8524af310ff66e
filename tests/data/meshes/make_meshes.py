#!/usr/bin/env python3
"""Writes the test meshes in this folder (our own simple geometry, no CAD):

  base.stl      binary STL, millimetres (the URDFs scale it by 0.001): a 12-sided prism,
                circumradius 45 mm, z 0..40 mm, the base of so101_class*.urdf.
  gripper.stl   ASCII STL, metres (scale 1): a palm 40 x 60 x 30 mm and two fingers
                16 x 10 x 60 mm at y = +-25 mm, along +z of gripper_link.
  upper_arm_mm_zup.dae   Collada, <unit meter="0.001"/> and Z_UP: a 30 x 40 x 120 mm box with
                its vertices at z -10..110 under a node translated by +10 (so z 0..120 mm).
  lower_arm_m_yup.dae    Collada, <unit meter="1"/> and Y_UP: a box x 0..0.135, y -0.010..0.020,
                z -0.012..0.018 m. URDF tools ignore <up_axis> (RViz, MoveIt), so it is drawn on
                the link's axes as written: x 0..135, y -10..20, z -12..18 mm; the asymmetric
                sides show a turn that should not be there.

Run it from anywhere: python3 tests/data/meshes/make_meshes.py (rewrites the four files).
"""
import math
import os
import struct

HERE = os.path.dirname(os.path.abspath(__file__))


def normal(a, b, c):
    u = [b[i] - a[i] for i in range(3)]
    v = [c[i] - a[i] for i in range(3)]
    n = [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]
    length = math.sqrt(sum(x * x for x in n)) or 1.0
    return [x / length for x in n]


def prism(n, r, z0, z1):
    """Triangles of a closed n-sided prism about z (counter-clockwise seen from outside)."""
    ring = [(r * math.cos(2 * math.pi * k / n), r * math.sin(2 * math.pi * k / n)) for k in range(n)]
    tris = []
    for k in range(n):
        (x0, y0), (x1, y1) = ring[k], ring[(k + 1) % n]
        tris += [((x0, y0, z0), (x1, y1, z0), (x1, y1, z1)), ((x0, y0, z0), (x1, y1, z1), (x0, y0, z1))]
        tris += [((0, 0, z0), (x1, y1, z0), (x0, y0, z0)), ((0, 0, z1), (x0, y0, z1), (x1, y1, z1))]
    return tris


def box_corners(lo, hi):
    return [(x, y, z) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]


# Corner index = 4*ix + 2*iy + iz (see box_corners); two outward triangles per face.
BOX_FACES = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5),   # x- / x+
             (0, 4, 5), (0, 5, 1), (2, 3, 7), (2, 7, 6),   # y- / y+
             (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]   # z- / z+


def box_tris(lo, hi):
    c = box_corners(lo, hi)
    return [(c[a], c[b], c[d]) for a, b, d in BOX_FACES]


def write_binary_stl(path, tris, header):
    with open(path, 'wb') as f:
        f.write(header.encode().ljust(80, b' ')[:80])
        f.write(struct.pack('<I', len(tris)))
        for t in tris:
            f.write(struct.pack('<3f', *normal(*t)))
            for p in t:
                f.write(struct.pack('<3f', *p))
            f.write(struct.pack('<H', 0))


def write_ascii_stl(path, tris, name):
    with open(path, 'w') as f:
        f.write(f'solid {name}\n')
        for t in tris:
            f.write('  facet normal {:.6g} {:.6g} {:.6g}\n    outer loop\n'.format(*normal(*t)))
            for p in t:
                f.write('      vertex {:.6g} {:.6g} {:.6g}\n'.format(*p))
            f.write('    endloop\n  endfacet\n')
        f.write(f'endsolid {name}\n')


def write_dae(path, lo, hi, unit_name, meter, up_axis, translate):
    c = box_corners(lo, hi)
    floats = ' '.join('{:.6g}'.format(v) for p in c for v in p)
    idx = ' '.join(str(i) for face in BOX_FACES for i in face)
    node_tf = '<translate>{:.6g} {:.6g} {:.6g}</translate>'.format(*translate)
    with open(path, 'w') as f:
        f.write(f'''<?xml version="1.0" encoding="utf-8"?>
<!-- Written by tests/data/meshes/make_meshes.py: one box, to test the UI's Collada unit and up-axis handling. -->
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
  <asset>
    <contributor><authoring_tool>telearm make_meshes.py</authoring_tool></contributor>
    <created>2026-12-13T00:00:00</created>
    <modified>2026-12-13T00:00:00</modified>
    <unit name="{unit_name}" meter="{meter}"/>
    <up_axis>{up_axis}</up_axis>
  </asset>
  <library_geometries>
    <geometry id="box" name="box">
      <mesh>
        <source id="box-positions">
          <float_array id="box-positions-array" count="24">{floats}</float_array>
          <technique_common>
            <accessor source="#box-positions-array" count="8" stride="3">
              <param name="X" type="float"/><param name="Y" type="float"/><param name="Z" type="float"/>
            </accessor>
          </technique_common>
        </source>
        <vertices id="box-vertices"><input semantic="POSITION" source="#box-positions"/></vertices>
        <triangles count="12">
          <input semantic="VERTEX" source="#box-vertices" offset="0"/>
          <p>{idx}</p>
        </triangles>
      </mesh>
    </geometry>
  </library_geometries>
  <library_visual_scenes>
    <visual_scene id="scene" name="scene">
      <node id="box-node" name="box">
        {node_tf}
        <instance_geometry url="#box"/>
      </node>
    </visual_scene>
  </library_visual_scenes>
  <scene><instance_visual_scene url="#scene"/></scene>
</COLLADA>
''')


write_binary_stl(os.path.join(HERE, 'base.stl'), prism(12, 45.0, 0.0, 40.0),
                 'telearm test mesh: so101_class base, 12-sided prism r 45 mm, z 0..40 mm (mm units)')
gripper = box_tris((-0.02, -0.03, 0.0), (0.02, 0.03, 0.03))
for y0 in (-0.03, 0.02):
    gripper += box_tris((-0.008, y0, 0.03), (0.008, y0 + 0.01, 0.09))
write_ascii_stl(os.path.join(HERE, 'gripper.stl'), gripper, 'so101_class_gripper')
write_dae(os.path.join(HERE, 'upper_arm_mm_zup.dae'), (-15, -20, -10), (15, 20, 110), 'millimeter', '0.001', 'Z_UP', (0, 0, 10))
write_dae(os.path.join(HERE, 'lower_arm_m_yup.dae'), (0, -0.010, -0.012), (0.135, 0.020, 0.018), 'meter', '1', 'Y_UP', (0, 0, 0))
