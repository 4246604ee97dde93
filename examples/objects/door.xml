<!-- A door in a frame, for `screwgraph open --object` (docs/cli.md).

  screwgraph open --object examples/objects/door.xml --handle-site handle --joint hinge

Object frame: origin on the floor at the centre of the frame's front plane, x out of the front (towards
whoever opens the door), z up. The door (0.40 m wide, 0.50 m tall, 18 mm thick, 2 kg) is hinged on its
left edge as seen from the front; its bar handle (2 cm thick, 16 cm long, its axis 4.5 cm off the door,
so 3.5 cm of room behind it for the fingers) is vertical, 6 cm from the free edge, 0.35 m above the floor.

The hinge is written the way many converted models are: `+qpos` closes the door (range -110..0 deg),
so `screwgraph` has to work out the opening direction itself (it does: +theta moves the handle out
along the site's z).

The site `handle` sits at the centre of the bar with z out of the door and x along the bar, so a
gripper closing along the site's y grasps the bar. The frame uses contype=1, conaffinity=2 (like the
built-in cabinets): door and frame never touch each other, but both touch the robot.
-->
<mujoco model="door">
  <compiler angle="degree"/>
  <default>
    <geom contype="1" conaffinity="2"/>
    <default class="wood">
      <geom type="box" rgba="0.62 0.5 0.38 1"/>
    </default>
    <default class="steel">
      <geom rgba="0.55 0.56 0.58 1"/>
    </default>
  </default>
  <worldbody>
    <body name="frame">
      <!-- Posts left and right of the door, a lintel above it and a sill below (all static). -->
      <geom name="post_left" class="wood" pos="-0.02 -0.225 0.32" size="0.02 0.02 0.32"/>
      <geom name="post_right" class="wood" pos="-0.02 0.225 0.32" size="0.02 0.02 0.32"/>
      <geom name="lintel" class="wood" pos="-0.02 0 0.62" size="0.02 0.205 0.02"/>
      <geom name="sill" class="wood" pos="-0.02 0 0.05" size="0.02 0.205 0.05"/>
      <geom name="foot" class="wood" pos="-0.15 0 0.01" size="0.15 0.245 0.01"/>
      <body name="door" pos="0.002 -0.2 0">
        <joint name="hinge" type="hinge" axis="0 0 1" range="-110 0" damping="0.5" frictionloss="0.3"
               armature="0.01"/>
        <geom name="panel" type="box" pos="0.009 0.2 0.355" size="0.009 0.198 0.245" mass="2"
              rgba="0.85 0.82 0.74 1"/>
        <geom name="handle_bar" class="steel" type="capsule" pos="0.063 0.34 0.355" size="0.01 0.08"
              mass="0.1"/>
        <geom name="handle_post_top" class="steel" type="cylinder" pos="0.0405 0.34 0.42"
              size="0.006 0.0225" zaxis="1 0 0" mass="0.02"/>
        <geom name="handle_post_bottom" class="steel" type="cylinder" pos="0.0405 0.34 0.29"
              size="0.006 0.0225" zaxis="1 0 0" mass="0.02"/>
        <site name="handle" pos="0.063 0.34 0.355" xyaxes="0 0 1 0 -1 0" size="0.008" rgba="1 0.2 0.2 0"/>
      </body>
    </body>
  </worldbody>
</mujoco>
