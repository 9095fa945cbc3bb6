<!-- diff_drive.xml: the differential-drive robot of tests/physics/test_physics.py, in MuJoCo's
     MJCF. A box chassis on a free joint, two wheels (r = 0.05 m, track 0.30 m) on hinges, a
     frictionless caster sphere behind the axle, a floor; 6.5 kg in all; 1 ms steps. Each wheel has
     a velocity actuator (torque = kv (ctrl - wheel speed), capped at 1 N m by forcerange): a
     first-order wheel-speed servo whose time constant is the robot's inertia seen at the wheel
     over kv (about 30 ms at this kv; the test measures it with steps of v and of w, sets kv to the
     table's robot part and prints both). The test also sets the wheel radius and the track from
     the robot part, and scales the masses, the inertias and kv for its heavier, slower robot; the
     numbers here are the default robot's.

     The centre of mass lies 4.5 cm behind the axle, so the caster carries a third of the weight
     (a moment of 2.9 N m about the axle) and the reaction of the wheel torques (at most 2 x 1 N m)
     never lifts it: the chassis stays level on three points. Balanced over its axle, it rocked on
     its wheels and fed its pitch into the wheel-speed servos. -->
<mujoco model="pdc-diff-drive">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81"/>
  <worldbody>
    <!-- MuJoCo takes the larger condim and the larger friction of a contact's two geoms: the floor
         has neither, so the caster (condim 1, no friction) slides freely and the wheels' own
         friction (condim 3, 1.0) is the tyres'. -->
    <geom name="floor" type="plane" size="50 50 0.1" condim="1" friction="0 0 0" solref="0.005 1"/>
    <body name="chassis" pos="0 0 0.05">
      <freejoint name="root"/>
      <geom name="chassis" type="box" size="0.18 0.12 0.03" pos="-0.05 0 0.01" mass="5.75"/>
      <geom name="caster" type="sphere" size="0.02" pos="-0.14 0 -0.03" mass="0.05" condim="1"
            friction="0 0 0"/>
      <!-- Spheres touch the floor at one point (a cylinder at its two rim edges); the hinge
           axis is the axle (y). -->
      <body name="left_wheel" pos="0 0.15 0">
        <joint name="left" type="hinge" axis="0 1 0"/>
        <geom name="left_wheel" type="sphere" size="0.05" mass="0.35" condim="3" friction="1 0.005 0.0001"
              solref="0.005 1"/>
      </body>
      <body name="right_wheel" pos="0 -0.15 0">
        <joint name="right" type="hinge" axis="0 1 0"/>
        <geom name="right_wheel" type="sphere" size="0.05" mass="0.35" condim="3" friction="1 0.005 0.0001"
              solref="0.005 1"/>
      </body>
    </body>
  </worldbody>
  <contact>
    <exclude body1="chassis" body2="left_wheel"/>
    <exclude body1="chassis" body2="right_wheel"/>
  </contact>
  <actuator>
    <velocity name="left" joint="left" kv="0.28" forcerange="-1 1"/>
    <velocity name="right" joint="right" kv="0.28" forcerange="-1 1"/>
  </actuator>
</mujoco>
