<!--
  warp_boxloco humanoid: 20 bodies, free root + 17 ball joints + 2 wrist hinges (nq 77, nv 59).
  Written for this project. Z up, x forward, y left; metres, kilograms, seconds. Rest pose
  (qpos0) is a T-pose, palms down. Proportions of a 1.72 m adult; segment masses follow
  anthropometric tables (65.9 kg in total) and inertias come from the capsule/box/sphere geoms
  (inertiafromgeom). Joint order follows the paper's released character so that generalized
  coordinates line up: lhip lknee lankle rhip rknee rankle lowerback upperback chest lowerneck
  upperneck lclavicle lshoulder lelbow lwrist rclavicle rshoulder relbow rwrist.
  PD gains per joint live in <custom> numerics "pd_<joint>" = kp [N m/rad], kd [N m s/rad],
  residual-torque limit [N m] (paper's released gains: kd = kp / 20).
  Character geoms use contype 2 / conaffinity 1: they touch the ground and objects, never
  each other.
-->
<mujoco model="warp_boxloco_humanoid">
  <compiler angle="degree" inertiafromgeom="true" autolimits="true"/>
  <option timestep="0.008333333333333333" gravity="0 0 -9.81"/>

  <default>
    <joint type="ball" armature="0.01" damping="0"/>
    <geom contype="2" conaffinity="1" friction="1.0 0.005 0.0001"/>
    <default class="leg">
      <geom type="capsule"/>
    </default>
    <default class="spine">
      <joint range="0 45"/>
      <geom type="capsule"/>
    </default>
    <default class="arm">
      <geom type="capsule"/>
    </default>
    <default class="ground">
      <geom type="plane" contype="1" conaffinity="1" friction="1.0 0.005 0.0001"/>
    </default>
  </default>

  <worldbody>
    <geom name="floor" class="ground" size="50 50 0.1"/>
    <body name="pelvis" pos="0 0 0.955">
      <freejoint name="root"/>
      <geom name="pelvis" type="capsule" fromto="0 -0.07 0 0 0.07 0" size="0.09" mass="8.0"/>

      <body name="lhip" pos="-0.01 0.09 -0.07" childclass="leg">
        <joint name="lhip" range="0 120"/>
        <geom name="lthigh" fromto="0 0 -0.05 0 0 -0.35" size="0.06" mass="7.0"/>
        <body name="lknee" pos="0 0 -0.40">
          <joint name="lknee" range="0 150"/>
          <geom name="lshin" fromto="0 0 -0.05 0 0 -0.36" size="0.045" mass="3.5"/>
          <body name="lankle" pos="0 0 -0.41">
            <joint name="lankle" range="0 60"/>
            <geom name="lfoot" type="box" pos="0.045 0 -0.045" size="0.10 0.045 0.03" mass="1.0"/>
          </body>
        </body>
      </body>

      <body name="rhip" pos="-0.01 -0.09 -0.07" childclass="leg">
        <joint name="rhip" range="0 120"/>
        <geom name="rthigh" fromto="0 0 -0.05 0 0 -0.35" size="0.06" mass="7.0"/>
        <body name="rknee" pos="0 0 -0.40">
          <joint name="rknee" range="0 150"/>
          <geom name="rshin" fromto="0 0 -0.05 0 0 -0.36" size="0.045" mass="3.5"/>
          <body name="rankle" pos="0 0 -0.41">
            <joint name="rankle" range="0 60"/>
            <geom name="rfoot" type="box" pos="0.045 0 -0.045" size="0.10 0.045 0.03" mass="1.0"/>
          </body>
        </body>
      </body>

      <body name="lowerback" pos="-0.02 0 0.10" childclass="spine">
        <joint name="lowerback"/>
        <geom name="lowerback" fromto="0 -0.06 0.06 0 0.06 0.06" size="0.08" mass="5.0"/>
        <body name="upperback" pos="0.01 0 0.13">
          <joint name="upperback"/>
          <geom name="upperback" fromto="0 -0.065 0.05 0 0.065 0.05" size="0.085" mass="6.0"/>
          <body name="chest" pos="0 0 0.11">
            <joint name="chest"/>
            <geom name="chest" fromto="-0.01 -0.08 0.06 -0.01 0.08 0.06" size="0.09" mass="8.0"/>
            <body name="lowerneck" pos="-0.01 0 0.15">
              <joint name="lowerneck" range="0 60"/>
              <geom name="neck" fromto="0 0 0.01 0 0 0.07" size="0.04" mass="1.0"/>
              <body name="upperneck" pos="0 0 0.09">
                <joint name="upperneck" range="0 60"/>
                <geom name="head" type="sphere" pos="0.01 0 0.09" size="0.095" mass="4.5"/>
              </body>
            </body>

            <body name="lclavicle" pos="-0.01 0.03 0.12" childclass="arm">
              <joint name="lclavicle" range="0 30"/>
              <geom name="lclavicle" fromto="0 0.02 0 0 0.11 0" size="0.04" mass="1.5"/>
              <body name="lshoulder" pos="0 0.14 0">
                <joint name="lshoulder" range="0 170"/>
                <geom name="luparm" fromto="0 0.03 0 0 0.25 0" size="0.04" mass="2.0"/>
                <body name="lelbow" pos="0 0.28 0">
                  <joint name="lelbow" range="0 150"/>
                  <geom name="lforearm" fromto="0 0.03 0 0 0.22 0" size="0.035" mass="1.2"/>
                  <body name="lwrist" pos="0 0.25 0">
                    <joint name="lwrist" type="hinge" axis="1 0 0" range="-70 70"/>
                    <geom name="lhand" type="box" pos="0 0.075 0" size="0.04 0.075 0.02" mass="0.5"/>
                  </body>
                </body>
              </body>
            </body>

            <body name="rclavicle" pos="-0.01 -0.03 0.12" childclass="arm">
              <joint name="rclavicle" range="0 30"/>
              <geom name="rclavicle" fromto="0 -0.02 0 0 -0.11 0" size="0.04" mass="1.5"/>
              <body name="rshoulder" pos="0 -0.14 0">
                <joint name="rshoulder" range="0 170"/>
                <geom name="ruparm" fromto="0 -0.03 0 0 -0.25 0" size="0.04" mass="2.0"/>
                <body name="relbow" pos="0 -0.28 0">
                  <joint name="relbow" range="0 150"/>
                  <geom name="rforearm" fromto="0 -0.03 0 0 -0.22 0" size="0.035" mass="1.2"/>
                  <body name="rwrist" pos="0 -0.25 0">
                    <joint name="rwrist" type="hinge" axis="1 0 0" range="-70 70"/>
                    <geom name="rhand" type="box" pos="0 -0.075 0" size="0.04 0.075 0.02" mass="0.5"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <custom>
    <!-- kp [N m/rad], kd [N m s/rad], residual torque limit [N m] -->
    <numeric name="pd_lhip" data="250 12.5 375"/>
    <numeric name="pd_lknee" data="150 7.5 225"/>
    <numeric name="pd_lankle" data="100 5 100"/>
    <numeric name="pd_rhip" data="250 12.5 375"/>
    <numeric name="pd_rknee" data="150 7.5 225"/>
    <numeric name="pd_rankle" data="100 5 100"/>
    <numeric name="pd_lowerback" data="150 7.5 150"/>
    <numeric name="pd_upperback" data="150 7.5 150"/>
    <numeric name="pd_chest" data="150 7.5 150"/>
    <numeric name="pd_lowerneck" data="150 7.5 150"/>
    <numeric name="pd_upperneck" data="150 7.5 150"/>
    <numeric name="pd_lclavicle" data="100 5 100"/>
    <numeric name="pd_lshoulder" data="100 5 100"/>
    <numeric name="pd_lelbow" data="100 5 100"/>
    <numeric name="pd_lwrist" data="100 5 100"/>
    <numeric name="pd_rclavicle" data="100 5 100"/>
    <numeric name="pd_rshoulder" data="100 5 100"/>
    <numeric name="pd_relbow" data="100 5 100"/>
    <numeric name="pd_rwrist" data="100 5 100"/>
  </custom>
</mujoco>
