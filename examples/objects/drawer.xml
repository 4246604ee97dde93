<!-- A chest with one drawer, for `screwgraph open --object` (docs/cli.md).

  screwgraph open --object examples/objects/drawer.xml --handle-site pull --joint slide

Object frame: origin on the floor at the centre of the chest's front plane, x out of the front, z up.
The carcass is 0.50 m wide, 0.40 m deep and 0.60 m tall; the drawer front (0.46 x 0.20 m, 2 kg with
its box) slides out along +x by up to 0.30 m. Its horizontal bar handle (2 cm thick, 16 cm long, 4.5 cm
off the front) is centred, 0.48 m above the floor.

The site `pull` sits at the centre of the bar with z out of the front and x along the bar. Carcass and
drawer use contype=1, conaffinity=2: they never touch each other (the joint range keeps the drawer in),
but both touch the robot.
-->
<mujoco model="drawer">
  <compiler angle="radian"/>
  <default>
    <geom contype="1" conaffinity="2" type="box"/>
    <default class="carcass">
      <geom rgba="0.62 0.5 0.38 1"/>
    </default>
    <default class="box">
      <geom rgba="0.7 0.6 0.48 1" mass="0.1"/>
    </default>
    <default class="steel">
      <geom rgba="0.55 0.56 0.58 1"/>
    </default>
  </default>
  <worldbody>
    <body name="chest">
      <geom name="side_left" class="carcass" pos="-0.2 -0.241 0.3" size="0.2 0.009 0.3"/>
      <geom name="side_right" class="carcass" pos="-0.2 0.241 0.3" size="0.2 0.009 0.3"/>
      <geom name="top" class="carcass" pos="-0.2 0 0.591" size="0.2 0.232 0.009"/>
      <geom name="bottom" class="carcass" pos="-0.2 0 0.009" size="0.2 0.232 0.009"/>
      <geom name="back" class="carcass" pos="-0.391 0 0.3" size="0.009 0.232 0.282"/>
      <geom name="shelf" class="carcass" pos="-0.2 0 0.369" size="0.19 0.232 0.009"/>
      <!-- The lower part is closed by a fixed panel. -->
      <geom name="lower_panel" class="carcass" pos="0.009 0 0.19" size="0.009 0.23 0.17"
            rgba="0.85 0.82 0.74 1"/>
      <body name="drawer" pos="0.002 0 0.48">
        <joint name="slide" type="slide" axis="1 0 0" range="0 0.3" damping="5" frictionloss="2"
               armature="0.01"/>
        <geom name="front" pos="0.009 0 0" size="0.009 0.23 0.1" mass="1.5" rgba="0.85 0.82 0.74 1"/>
        <geom name="box_bottom" class="box" pos="-0.17 0 -0.09" size="0.17 0.2 0.005"/>
        <geom name="box_left" class="box" pos="-0.17 -0.2 -0.02" size="0.17 0.005 0.07"/>
        <geom name="box_right" class="box" pos="-0.17 0.2 -0.02" size="0.17 0.005 0.07"/>
        <geom name="box_back" class="box" pos="-0.335 0 -0.02" size="0.005 0.2 0.07"/>
        <geom name="bar" class="steel" type="capsule" pos="0.063 0 0" size="0.01 0.08" zaxis="0 1 0"
              mass="0.1"/>
        <geom name="post_left" class="steel" type="cylinder" pos="0.0405 -0.065 0" size="0.006 0.0225"
              zaxis="1 0 0" mass="0.02"/>
        <geom name="post_right" class="steel" type="cylinder" pos="0.0405 0.065 0" size="0.006 0.0225"
              zaxis="1 0 0" mass="0.02"/>
        <site name="pull" pos="0.063 0 0" xyaxes="0 1 0 0 0 1" size="0.008" rgba="1 0.2 0.2 0"/>
      </body>
    </body>
  </worldbody>
</mujoco>
