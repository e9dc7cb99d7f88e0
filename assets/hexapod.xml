<!--
  The 18-DoF "pexod" hexapod (dimensions, masses, joint axes and limits, hip mounts of its
  published URDF; docs/design.md), written for MJX:
  * no default collisions (contype/conaffinity 0); explicit contact pairs only: feet and torso
    against the floor here; walls and columns with their pairs are added per arena by
    rfqd_jax.world.scene from the arena config;
  * position servos updated at the control rate (ctrl_dt 0.01 s, two 0.005 s physics steps), gains chosen by measurement
    (benchmarks/README.md, tests/world/test_hexapod_model.py);
  * timestep and solver iterations are the cheapest that keep the gait physically stable; the
    world config may override them.
  Tibiae are capsules from the knee to the foot sphere (same mass as the URDF's box + foot).
-->
<mujoco model="pexod">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" iterations="4" ls_iterations="6" integrator="implicitfast" cone="pyramidal"/>
  <default>
    <geom contype="0" conaffinity="0" friction="1.0 0.005 0.0001" rgba="0.3 0.3 0.35 1"/>
    <joint armature="0.005" damping="0.05"/>
    <position kp="20" kv="0.5" forcerange="-40 40" ctrlrange="-1.5708 1.5708"/>
    <default class="hip"><joint range="-1.5708 1.5708"/></default>
    <default class="pitch"><joint range="-1.5708 1.5708"/></default>
    <default class="foot"><geom rgba="0.1 0.1 0.1 1"/></default>
  </default>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" rgba="0.8 0.8 0.8 1"/>
    <body name="torso" pos="0 0 0.15">
      <freejoint name="root"/>
      <geom name="torso" type="box" size="0.114 0.0905 0.021" mass="0.6791" rgba="0.2 0.4 0.8 1"/>
      <body name="coxa_0" pos="0.093 -0.053 0" euler="0 0 -0.7864">
        <joint name="hip_0" class="hip" axis="0 0 1"/>
        <geom name="coxa_0" type="box" size="0.0305 0.0205 0.0205" pos="0.028 0 0" mass="0.0199"/>
        <body name="femur_0" pos="0.056 0 0">
          <joint name="femur_0" class="pitch" axis="0 1 0"/>
          <geom name="femur_0" type="box" size="0.05175 0.0212 0.01425" pos="0.0405 0 0" mass="0.1872"/>
          <body name="tibia_0" pos="0.081 0 0">
            <joint name="tibia_0" class="pitch" axis="0 -1 0"/>
            <geom name="tibia_0" type="capsule" fromto="0 0 0 0.039 0 -0.111" size="0.013" mass="0.0811"/>
            <geom name="foot_0" class="foot" type="sphere" pos="0.039 0 -0.111" size="0.025" mass="0.01"/>
          </body>
        </body>
      </body>
      <body name="coxa_1" pos="0.0 -0.075 0" euler="0 0 -1.5708">
        <joint name="hip_1" class="hip" axis="0 0 1"/>
        <geom name="coxa_1" type="box" size="0.0305 0.0205 0.0205" pos="0.028 0 0" mass="0.0199"/>
        <body name="femur_1" pos="0.056 0 0">
          <joint name="femur_1" class="pitch" axis="0 1 0"/>
          <geom name="femur_1" type="box" size="0.05175 0.0212 0.01425" pos="0.0405 0 0" mass="0.1872"/>
          <body name="tibia_1" pos="0.081 0 0">
            <joint name="tibia_1" class="pitch" axis="0 -1 0"/>
            <geom name="tibia_1" type="capsule" fromto="0 0 0 0.039 0 -0.111" size="0.013" mass="0.0811"/>
            <geom name="foot_1" class="foot" type="sphere" pos="0.039 0 -0.111" size="0.025" mass="0.01"/>
          </body>
        </body>
      </body>
      <body name="coxa_2" pos="-0.093 -0.053 0" euler="0 0 -2.3562">
        <joint name="hip_2" class="hip" axis="0 0 1"/>
        <geom name="coxa_2" type="box" size="0.0305 0.0205 0.0205" pos="0.028 0 0" mass="0.0199"/>
        <body name="femur_2" pos="0.056 0 0">
          <joint name="femur_2" class="pitch" axis="0 1 0"/>
          <geom name="femur_2" type="box" size="0.05175 0.0212 0.01425" pos="0.0405 0 0" mass="0.1872"/>
          <body name="tibia_2" pos="0.081 0 0">
            <joint name="tibia_2" class="pitch" axis="0 -1 0"/>
            <geom name="tibia_2" type="capsule" fromto="0 0 0 0.039 0 -0.111" size="0.013" mass="0.0811"/>
            <geom name="foot_2" class="foot" type="sphere" pos="0.039 0 -0.111" size="0.025" mass="0.01"/>
          </body>
        </body>
      </body>
      <body name="coxa_3" pos="-0.093 0.053 0" euler="0 0 2.3516">
        <joint name="hip_3" class="hip" axis="0 0 1"/>
        <geom name="coxa_3" type="box" size="0.0305 0.0205 0.0205" pos="0.028 0 0" mass="0.0199"/>
        <body name="femur_3" pos="0.056 0 0">
          <joint name="femur_3" class="pitch" axis="0 1 0"/>
          <geom name="femur_3" type="box" size="0.05175 0.0212 0.01425" pos="0.0405 0 0" mass="0.1872"/>
          <body name="tibia_3" pos="0.081 0 0">
            <joint name="tibia_3" class="pitch" axis="0 -1 0"/>
            <geom name="tibia_3" type="capsule" fromto="0 0 0 0.039 0 -0.111" size="0.013" mass="0.0811"/>
            <geom name="foot_3" class="foot" type="sphere" pos="0.039 0 -0.111" size="0.025" mass="0.01"/>
          </body>
        </body>
      </body>
      <body name="coxa_4" pos="0.0 0.075 0" euler="0 0 1.5708">
        <joint name="hip_4" class="hip" axis="0 0 1"/>
        <geom name="coxa_4" type="box" size="0.0305 0.0205 0.0205" pos="0.028 0 0" mass="0.0199"/>
        <body name="femur_4" pos="0.056 0 0">
          <joint name="femur_4" class="pitch" axis="0 1 0"/>
          <geom name="femur_4" type="box" size="0.05175 0.0212 0.01425" pos="0.0405 0 0" mass="0.1872"/>
          <body name="tibia_4" pos="0.081 0 0">
            <joint name="tibia_4" class="pitch" axis="0 -1 0"/>
            <geom name="tibia_4" type="capsule" fromto="0 0 0 0.039 0 -0.111" size="0.013" mass="0.0811"/>
            <geom name="foot_4" class="foot" type="sphere" pos="0.039 0 -0.111" size="0.025" mass="0.01"/>
          </body>
        </body>
      </body>
      <body name="coxa_5" pos="0.093 0.053 0" euler="0 0 0.7854">
        <joint name="hip_5" class="hip" axis="0 0 1"/>
        <geom name="coxa_5" type="box" size="0.0305 0.0205 0.0205" pos="0.028 0 0" mass="0.0199"/>
        <body name="femur_5" pos="0.056 0 0">
          <joint name="femur_5" class="pitch" axis="0 1 0"/>
          <geom name="femur_5" type="box" size="0.05175 0.0212 0.01425" pos="0.0405 0 0" mass="0.1872"/>
          <body name="tibia_5" pos="0.081 0 0">
            <joint name="tibia_5" class="pitch" axis="0 -1 0"/>
            <geom name="tibia_5" type="capsule" fromto="0 0 0 0.039 0 -0.111" size="0.013" mass="0.0811"/>
            <geom name="foot_5" class="foot" type="sphere" pos="0.039 0 -0.111" size="0.025" mass="0.01"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <contact>
    <pair name="floor_foot_0" geom1="floor" geom2="foot_0"/>
    <pair name="floor_foot_1" geom1="floor" geom2="foot_1"/>
    <pair name="floor_foot_2" geom1="floor" geom2="foot_2"/>
    <pair name="floor_foot_3" geom1="floor" geom2="foot_3"/>
    <pair name="floor_foot_4" geom1="floor" geom2="foot_4"/>
    <pair name="floor_foot_5" geom1="floor" geom2="foot_5"/>
    <pair name="floor_torso" geom1="floor" geom2="torso"/>
  </contact>
  <actuator>
    <position name="hip_0" joint="hip_0"/>
    <position name="femur_0" joint="femur_0"/>
    <position name="tibia_0" joint="tibia_0"/>
    <position name="hip_1" joint="hip_1"/>
    <position name="femur_1" joint="femur_1"/>
    <position name="tibia_1" joint="tibia_1"/>
    <position name="hip_2" joint="hip_2"/>
    <position name="femur_2" joint="femur_2"/>
    <position name="tibia_2" joint="tibia_2"/>
    <position name="hip_3" joint="hip_3"/>
    <position name="femur_3" joint="femur_3"/>
    <position name="tibia_3" joint="tibia_3"/>
    <position name="hip_4" joint="hip_4"/>
    <position name="femur_4" joint="femur_4"/>
    <position name="tibia_4" joint="tibia_4"/>
    <position name="hip_5" joint="hip_5"/>
    <position name="femur_5" joint="femur_5"/>
    <position name="tibia_5" joint="tibia_5"/>
  </actuator>
</mujoco>
