<!--
  Robotiq 2F-85 adaptive gripper, written for this project (parallel-grip mode). Numbers and their sources:
  README.md in this folder ("Robotiq 2F-85").

  Gripper frame (body `gripper_base`, origin = centre of the mounting face): z = approach (out of the
  gripper), y = closing direction (left finger on +y), x = hand thickness.

  Linkage: each finger is a parallelogram four-bar. A driver bar (length 57 mm) turns on a pivot in the
  housing; the finger link rides on its tip with an equal-and-opposite hinge (joint equality), so the pad
  stays parallel and moves on the real circular arc (pads 85 mm apart open, touching closed; the fingertips
  advance ~10 mm along z while closing). The two fingers are coupled (joint equality) as the real single
  screw drive couples them.

  Drive: actuator `fingers` pulls on the spatial tendon `fingers_gap` stretched between the two finger links at
  pad height, so its force is the pad normal force (N) whatever the linkage angle. ctrl is the real
  0..255 position scale: ctrl 0 -> 85 mm between the pads, 255 -> 0 mm (linear). The force limit
  (actuator forcerange, N) is the grip force setting (20..235 N); the tendon damping (N s/m) = force / speed
  makes the fingers close at the commanded speed while the force limit is active (rig/gripper.py sets both).

  Site `tcp`: the grasp frame of the Supermarket-6DoF dataset: +x = approach, z = closing direction,
  y = hand thickness, 128 mm in front of the mounting face. quat = w x y z.
-->
<mujoco model="robotiq_2f85">
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10" noslip_iterations="2"/>

  <default>
    <default class="2f85">
      <joint axis="1 0 0" armature="0.02" damping="0.002"/>
      <site size="0.004" group="4" rgba="0 1 0 1"/>
      <equality solref="0.004 1" solimp="0.99 0.999 0.001"/>
      <default class="2f85_visual">
        <geom type="box" contype="0" conaffinity="0" group="2" density="0" material="2f85_black"/>
      </default>
      <default class="2f85_collision">
        <geom type="box" contype="2" conaffinity="1" group="3" density="0" condim="3"
              friction="0.6 0.005 0.0001" rgba="0.8 0.5 0.5 0.4"/>
        <!-- silicone pad, one soft-finger contact per finger: an ellipsoid with the pad's 22 x 37.5 x 8 mm
             extents (facts §4), which MuJoCo's multi-point convex collision does not split into contacts at
             the pad's corners; condim 4 = torsional friction, set from the contact patch by the rig -->
        <default class="2f85_pad">
          <geom type="ellipsoid" condim="4" friction="1.0 0.01 0.0001" solref="0.004 1" solimp="0.95 0.99 0.001"
                priority="1" rgba="0.2 0.2 0.2 1"/>
        </default>
      </default>
    </default>
  </default>

  <asset>
    <material name="2f85_black" rgba="0.1 0.1 0.1 1" specular="0.3"/>
    <material name="2f85_grey" rgba="0.45 0.46 0.48 1" specular="0.5" shininess="0.5"/>
    <material name="2f85_silver" rgba="0.75 0.76 0.78 1" specular="0.6" shininess="0.6"/>
  </asset>

  <worldbody>
    <body name="gripper_base" childclass="2f85" gravcomp="1">
      <!-- 0.925 kg in all (facts §4): 0.805 kg housing + 2 x 0.06 kg fingers; box inertia 68 x 86 x 70 mm -->
      <inertial mass="0.805" pos="0 0 0.04" diaginertia="0.000825 0.000639 0.000806"/>
      <geom class="2f85_visual" type="cylinder" size="0.0375 0.006" pos="0 0 0.006" material="2f85_silver"/>
      <geom class="2f85_visual" size="0.034 0.043 0.029" pos="0 0 0.041"/>
      <geom class="2f85_visual" size="0.0345 0.02 0.015" pos="0 0 0.057" material="2f85_grey"/>
      <geom class="2f85_collision" type="cylinder" size="0.0375 0.006" pos="0 0 0.006"/>
      <geom class="2f85_collision" size="0.034 0.043 0.029" pos="0 0 0.041"/>
      <site name="tcp" pos="0 0 0.128" quat="0.5 -0.5 -0.5 -0.5" size="0.006" rgba="1 0.6 0 1"/>

      <!-- left finger (+y). Driver pivot 30 mm off-axis, 68 mm above the mounting face; bar 57 mm at
           0.63 rad outward when open; closing turns it by up to 0.787115 rad (pads touch). -->
      <body name="left_driver" pos="0 0.030 0.068" gravcomp="1">
        <inertial mass="0.02" pos="0 0.0168 0.0230" diaginertia="6e-6 6e-6 1e-6"/>
        <joint name="left_driver_joint" range="0 0.787115"/>
        <geom class="2f85_visual" type="capsule" size="0.0075" fromto="0 0 0 0 0.0335813 0.0460576"
              material="2f85_grey"/>
        <geom class="2f85_collision" type="capsule" size="0.0075" fromto="0 0 0 0 0.0335813 0.0460576"/>
        <body name="left_finger" pos="0 0.0335813 0.0460576" gravcomp="1">
          <inertial mass="0.04" pos="0 -0.010 0.012" diaginertia="1.2e-5 1.0e-5 4e-6"/>
          <joint name="left_finger_joint" range="-0.787115 0"/>
          <geom class="2f85_visual" size="0.009 0.005 0.012" pos="0 -0.002 0.002" material="2f85_grey"/>
          <geom class="2f85_visual" size="0.011 0.005 0.025125" pos="0 -0.0080813 0.0133174"
                material="2f85_grey"/>
          <geom class="2f85_visual" size="0.011 0.004 0.01875" pos="0 -0.0170813 0.0181924"/>
          <geom class="2f85_collision" size="0.011 0.005 0.025125" pos="0 -0.0080813 0.0133174"/>
          <geom class="2f85_pad" name="left_pad" size="0.011 0.004 0.01875" pos="0 -0.0170813 0.0181924"/>
          <site name="left_gap_site" pos="0 0 0.0181924"/>
          <site name="left_pad_face" pos="0 -0.0210813 0.0181924"/>
        </body>
      </body>

      <!-- right finger (-y), the mirror image; joint axes -x so that positive angles close both fingers -->
      <body name="right_driver" pos="0 -0.030 0.068" gravcomp="1">
        <inertial mass="0.02" pos="0 -0.0168 0.0230" diaginertia="6e-6 6e-6 1e-6"/>
        <joint name="right_driver_joint" axis="-1 0 0" range="0 0.787115"/>
        <geom class="2f85_visual" type="capsule" size="0.0075" fromto="0 0 0 0 -0.0335813 0.0460576"
              material="2f85_grey"/>
        <geom class="2f85_collision" type="capsule" size="0.0075" fromto="0 0 0 0 -0.0335813 0.0460576"/>
        <body name="right_finger" pos="0 -0.0335813 0.0460576" gravcomp="1">
          <inertial mass="0.04" pos="0 0.010 0.012" diaginertia="1.2e-5 1.0e-5 4e-6"/>
          <joint name="right_finger_joint" axis="-1 0 0" range="-0.787115 0"/>
          <geom class="2f85_visual" size="0.009 0.005 0.012" pos="0 0.002 0.002" material="2f85_grey"/>
          <geom class="2f85_visual" size="0.011 0.005 0.025125" pos="0 0.0080813 0.0133174"
                material="2f85_grey"/>
          <geom class="2f85_visual" size="0.011 0.004 0.01875" pos="0 0.0170813 0.0181924"/>
          <geom class="2f85_collision" size="0.011 0.005 0.025125" pos="0 0.0080813 0.0133174"/>
          <geom class="2f85_pad" name="right_pad" size="0.011 0.004 0.01875" pos="0 0.0170813 0.0181924"/>
          <site name="right_gap_site" pos="0 0 0.0181924"/>
          <site name="right_pad_face" pos="0 0.0210813 0.0181924"/>
        </body>
      </body>
    </body>
  </worldbody>

  <tendon>
    <!-- length = pad gap + 2 x 0.0210813 m (each site sits 21.08 mm behind its pad face, at pad height) -->
    <spatial name="fingers_gap" damping="976.7" width="0.002" rgba="0.2 0.8 0.2 0.5" group="4">
      <site site="left_gap_site"/>
      <site site="right_gap_site"/>
    </spatial>
  </tendon>

  <equality>
    <!-- parallelogram: the finger link counter-rotates by the driver angle -> pad stays parallel -->
    <joint class="2f85" name="left_parallel" joint1="left_finger_joint" joint2="left_driver_joint"
           polycoef="0 -1 0 0 0"/>
    <joint class="2f85" name="right_parallel" joint1="right_finger_joint" joint2="right_driver_joint"
           polycoef="0 -1 0 0 0"/>
    <!-- one screw drives both fingers -->
    <joint class="2f85" name="finger_coupling" joint1="right_driver_joint" joint2="left_driver_joint"
           polycoef="0 1 0 0 0"/>
  </equality>

  <actuator>
    <!-- force (N, + opens) = kp (l_target(ctrl) - l) - kv l_dot, kp = 5e4 N/m, kv = 50 N s/m,
         l_target = 0.1271626 m - ctrl x 0.085 / 255 m. Default force limit: the real rig's 150/255 setting
         = 146.5 N (facts §4). -->
    <general name="fingers" tendon="fingers_gap" ctrlrange="0 255" forcerange="-146.5 146.5" biastype="affine"
             gainprm="-16.6666667" biasprm="6358.13 -50000 -50"/>
  </actuator>
</mujoco>
