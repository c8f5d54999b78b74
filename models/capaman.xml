<!--
  CaPaMan (Cassino Parallel Manipulator): closed-chain MJCF model.

  This file is the single source of truth for the robot's geometry and inertia: the analytic model
  in capaman_sim reads every dimension, mass and inertia from the compiled model (capaman_sim.model).

  Frames (docs/mechanism.md, the paper's eq. 1-5):
  - world: origin O at the centre of the fixed platform (FP), Z up, X towards leg 1's base centre.
  - leg k (k = 1, 2, 3): body base_k at O_k = r_f (cos g_k, sin g_k, 0), g_k = 0, 120, 240 deg,
    rotated by g_k about Z, so its X axis is radial (normal to the parallelogram plane, the
    prismatic axis), Y runs along the base, Z is up.
  - The parallelogram A B C D lies in the leg's plane x = 0: A = (0, -a/2, 0), D = (0, +a/2, 0).
    The crank A-B is actuated; its joint value is the paper's alpha_k (angle from +Y towards +Z).
    The coupler B-C (length a) is a tree child of the crank; its hinge reads -alpha_k, so it stays
    horizontal. The follower D-C is a separate child of the base; an equality connect at C closes
    the parallelogram (3 rows, of which one, along the parallel hinge axes, is redundant).
  - The connecting bar (height h) stands on the coupler's midpoint; on its top the slider moves
    along the leg's X axis; its joint value is the leg-frame x of the ball joint H_k.
  - The moving platform (MP) is a free body; its frame is the paper's P X_P Y_P Z_P (origin P at
    the centre of the ball-joint circle, X_P through H_1). Three equality connects between the
    sliders' and the platform's H_k sites are the ball joints. So the tree has 4 x 3 + 6 = 18 DOF,
    the loops remove 3 x 2 + 3 x 3 = 15, and the mechanism has the 3 DOF of the paper.

  The model configuration (qpos0) is the home pose: every alpha_k = 90 deg, where y_k = 0,
  z_k = b + h and the platform is level at P = (0, 0, b + h), R = I. All loops close there exactly,
  so qpos0 and the keyframe "home" are consistent states.

  Dimensions are the nominal values recalled from the CaPaMan literature (docs/mujoco-model.md; unverified: the
  paper gives none): a = 200 mm, b = 80 mm, h = 50 mm, r_p = r_f = 100 mm.
  Masses: MuJoCo computes mass and inertia from the geoms' shapes and the stated densities
  (aluminium 6061, 2700 kg/m^3, for links and platform; steel, 7850 kg/m^3, for the sliders).
  No published masses exist; the platform is a 10 mm aluminium disc of radius 120 mm (about
  1.22 kg).
-->
<mujoco model="capaman">
  <!-- Radians everywhere: joint refs and ranges below are in radians. -->
  <compiler angle="radian" autolimits="true" inertiafromgeom="true"/>

  <!--
    timestep 0.5 ms: stiff loop constraints (solref time constant 2 ms, below) need a timestep of
    at most half their time constant; 0.5 ms leaves a factor 4.
    Integrator RK4, with the replay setting its controls at every stage from the plan
    (capaman_sim/simulation/replay.py). Measured on the five optima of capaman reproduce at 0.5 ms
    (feed-forward RMS torque error / power balance; tolerances 1e-3 / 1e-2):
      Euler, control held over the step    3.1e-3 to 6.0e-3 / 1.2e-2 to 1.9e-2 (both fail: first
                                           order, the position update runs ahead of the plan)
      RK4, control held over the step      ~1.2 / ~1.0 (the held reference lags by h/2)
      RK4, control at every stage          2.7e-5 to 5.0e-5 / 4.6e-5 to 3.4e-4 (chosen)
    and the loop violation falls from 2.9e-6 to 4.8e-6 m (Euler) to 3.7e-8 to 5.0e-8 m. RK4 costs
    about three times Euler per step (four forward passes). The implicit integrators (and Euler
    with joint damping) apply velocity derivatives through M + h D after the constraint solve,
    which breaks the loop constraints of this closed chain under a stiff servo (loop error 3e-4 m
    instead of 8e-6 m, measured).
    Contacts are disabled through the geoms' contype/conaffinity: the analytic model has none.
  -->
  <option timestep="0.0005" gravity="0 0 -9.81" integrator="RK4"/>

  <default>
    <!-- No contacts: links of a real CaPaMan never touch in its working range. -->
    <geom contype="0" conaffinity="0" density="2700" rgba="0.70 0.72 0.76 1"/>
    <!-- Frictionless, undamped, no armature: the paper's model (and the analytic one) has none. -->
    <joint damping="0" armature="0" frictionloss="0"/>
    <!--
      Loop closure. Default solref (0.02 1) lets the loops sag by millimetres. With MuJoCo's
      constraint stabilisation the loop error in motion grows with time constant x timestep
      (measured on case 1 at 0.5 ms: 8.4e-8 m at 4 ms, 2.2e-8 m at 2 ms with RK4; 1.0e-5 and
      5.0e-6 m with Euler), so the time constant is 2 ms, critically damped: the smallest MuJoCo
      accepts at timesteps up to 1 ms (it clamps timeconst to >= 2 timestep). 1 ms (= 2 timesteps)
      doubled the feed-forward torque error under RK4 (measured), so it stays at 2 ms. The impedance is 0.9999 everywhere, not the 0.99-0.999 often advised: at
      zero violation MuJoCo uses dmin, and a soft constraint then lets a fraction (1 - d) of the
      closing acceleration through. Measured at consistent states of case 1 with the analytic
      torques applied, the crank accelerations were off by 6 % with dmin = 0.99, 0.06 % with 0.9999.
    -->
    <equality solref="0.002 1" solimp="0.9999 0.9999 0.001 0.5 2"/>
    <default class="crank">
      <!-- alpha range 20-160 deg: beyond it the crank folds onto the base. Every case's angles
           (50-130 deg) lie inside; the range acts in MuJoCo as a limit constraint, and
           capaman evaluate judges every plan against it. -->
      <joint type="hinge" axis="1 0 0" range="0.3490658503988659 2.792526803190927"/>
      <!-- Crank A-B: aluminium rod, radius 8 mm, length b = 80 mm, pointing up at alpha = 90 deg. -->
      <geom type="capsule" fromto="0 0 0 0 0 0.08" size="0.008" rgba="0.85 0.35 0.20 1"/>
    </default>
    <default class="follower">
      <joint type="hinge" axis="1 0 0"/>
      <!-- Follower D-C: the same rod as the crank (a parallelogram: D-C = A-B = b). -->
      <geom type="capsule" fromto="0 0 0 0 0 0.08" size="0.008"/>
    </default>
    <default class="coupler">
      <joint type="hinge" axis="1 0 0"/>
    </default>
    <default class="slider">
      <joint type="slide" axis="1 0 0" range="-0.08 0.08"/>
      <!-- Slider: steel block 40 x 30 x 20 mm (0.188 kg). -->
      <geom type="box" size="0.020 0.015 0.010" density="7850" rgba="0.30 0.32 0.36 1"/>
    </default>
  </default>

  <visual>
    <global offwidth="640" offheight="480"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.55 0.55 0.55" specular="0.1 0.1 0.1"/>
    <!-- offscreen speed: 512 px shadow map, no multisampling (capaman_sim/rendering.py) -->
    <quality shadowsize="512" offsamples="0"/>
  </visual>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.65 0.78" rgb2="0.12 0.14 0.18"
             width="256" height="256"/>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256"
             rgb1="0.82 0.84 0.86" rgb2="0.74 0.76 0.78"/>
    <material name="floor" texture="grid" texrepeat="8 8"/>
  </asset>

  <worldbody>
    <light name="key" pos="0.4 -0.6 1.2" dir="-0.3 0.5 -1" directional="true"/>
    <!-- Floor and fixed platform: visual only (world geoms carry no dynamics). -->
    <geom name="floor" type="plane" size="0.5 0.5 0.01" pos="0 0 -0.02" material="floor"/>
    <geom name="fixed_platform" type="cylinder" size="0.17 0.01" pos="0 0 -0.01"
          rgba="0.35 0.38 0.42 1"/>

    <!-- Leg 1, g_1 = 0 deg: O_1 = r_f (1, 0, 0). -->
    <body name="base_1" pos="0.1 0 0">
      <body name="crank_1" pos="0 -0.1 0">
        <joint name="crank_1" class="crank" ref="1.5707963267948966"/>
        <geom name="crank_1" class="crank"/>
        <!-- Coupler B-C: hinge at B, the crank's tip (b = 80 mm). -->
        <body name="coupler_1" pos="0 0 0.08">
          <joint name="coupler_1" class="coupler" ref="-1.5707963267948966"/>
          <!-- Coupler: aluminium bar 200 x 20 x 10 mm from B to C (a = 200 mm). -->
          <geom name="coupler_1" type="box" pos="0 0.1 0" size="0.005 0.1 0.010"/>
          <!-- Connecting bar: aluminium rod, radius 8 mm, h = 50 mm, on the coupler's midpoint. -->
          <geom name="bar_1" type="cylinder" fromto="0 0.1 0 0 0.1 0.05" size="0.008"/>
          <site name="coupler_C_1" pos="0 0.2 0"/>
          <!-- Slider on the bar's top; at qpos0 H_1 has leg-frame x = r_p - r_f = 0. -->
          <body name="slider_1" pos="0 0.1 0.05">
            <joint name="slider_1" class="slider" ref="0"/>
            <geom name="slider_1" class="slider"/>
            <site name="slider_H_1"/>
          </body>
        </body>
      </body>
      <body name="follower_1" pos="0 0.1 0">
        <joint name="follower_1" class="follower" ref="1.5707963267948966"/>
        <geom name="follower_1" class="follower"/>
        <site name="follower_C_1" pos="0 0 0.08"/>
      </body>
    </body>

    <!-- Leg 2, g_2 = 120 deg: the same leg rotated about Z. -->
    <body name="base_2" pos="-0.05 0.08660254037844388 0" euler="0 0 2.0943951023931953">
      <body name="crank_2" pos="0 -0.1 0">
        <joint name="crank_2" class="crank" ref="1.5707963267948966"/>
        <geom name="crank_2" class="crank"/>
        <body name="coupler_2" pos="0 0 0.08">
          <joint name="coupler_2" class="coupler" ref="-1.5707963267948966"/>
          <geom name="coupler_2" type="box" pos="0 0.1 0" size="0.005 0.1 0.010"/>
          <geom name="bar_2" type="cylinder" fromto="0 0.1 0 0 0.1 0.05" size="0.008"/>
          <site name="coupler_C_2" pos="0 0.2 0"/>
          <body name="slider_2" pos="0 0.1 0.05">
            <joint name="slider_2" class="slider" ref="0"/>
            <geom name="slider_2" class="slider"/>
            <site name="slider_H_2"/>
          </body>
        </body>
      </body>
      <body name="follower_2" pos="0 0.1 0">
        <joint name="follower_2" class="follower" ref="1.5707963267948966"/>
        <geom name="follower_2" class="follower"/>
        <site name="follower_C_2" pos="0 0 0.08"/>
      </body>
    </body>

    <!-- Leg 3, g_3 = 240 deg. -->
    <body name="base_3" pos="-0.05 -0.08660254037844388 0" euler="0 0 4.1887902047863905">
      <body name="crank_3" pos="0 -0.1 0">
        <joint name="crank_3" class="crank" ref="1.5707963267948966"/>
        <geom name="crank_3" class="crank"/>
        <body name="coupler_3" pos="0 0 0.08">
          <joint name="coupler_3" class="coupler" ref="-1.5707963267948966"/>
          <geom name="coupler_3" type="box" pos="0 0.1 0" size="0.005 0.1 0.010"/>
          <geom name="bar_3" type="cylinder" fromto="0 0.1 0 0 0.1 0.05" size="0.008"/>
          <site name="coupler_C_3" pos="0 0.2 0"/>
          <body name="slider_3" pos="0 0.1 0.05">
            <joint name="slider_3" class="slider" ref="0"/>
            <geom name="slider_3" class="slider"/>
            <site name="slider_H_3"/>
          </body>
        </body>
      </body>
      <body name="follower_3" pos="0 0.1 0">
        <joint name="follower_3" class="follower" ref="1.5707963267948966"/>
        <geom name="follower_3" class="follower"/>
        <site name="follower_C_3" pos="0 0 0.08"/>
      </body>
    </body>

    <!-- Moving platform: P at height b + h = 130 mm at home; ball joints on radius r_p = 100 mm. -->
    <body name="platform" pos="0 0 0.13">
      <freejoint name="platform"/>
      <!-- Aluminium disc, radius 120 mm, 10 mm thick, centred on P (so its centre of mass is P);
           drawn translucent so that the legs and the path of P show through. -->
      <geom name="platform" type="cylinder" size="0.12 0.005" rgba="0.20 0.45 0.75 0.55"/>
      <site name="platform_H_1" pos="0.1 0 0"/>
      <site name="platform_H_2" pos="-0.05 0.08660254037844388 0"/>
      <site name="platform_H_3" pos="-0.05 -0.08660254037844388 0"/>
      <site name="platform_P" size="0.006" rgba="1 0.8 0 1"/>
    </body>
  </worldbody>

  <equality>
    <!-- Parallelograms: coupler tip C meets follower tip C. -->
    <connect name="parallelogram_1" site1="coupler_C_1" site2="follower_C_1"/>
    <connect name="parallelogram_2" site1="coupler_C_2" site2="follower_C_2"/>
    <connect name="parallelogram_3" site1="coupler_C_3" site2="follower_C_3"/>
    <!-- Ball joints H_k between slider and platform. -->
    <connect name="ball_1" site1="slider_H_1" site2="platform_H_1"/>
    <connect name="ball_2" site1="slider_H_2" site2="platform_H_2"/>
    <connect name="ball_3" site1="slider_H_3" site2="platform_H_3"/>
  </equality>

  <actuator>
    <!--
      Crank motors: ctrl is the torque at the crank in N m (gain 1, gear 1: the gearbox is written
      as its output torque). Each stands for a small brushed DC motor (24 V, about 20 W) with a
      two-stage planetary gearbox (about 20:1) on the crank axis: about 4 N m peak (intermittent)
      and about 1 N m continuous at the output, no-load speed about 50 rad/s. The peak is the
      forcerange below, which MuJoCo clamps every actuator force to and the analytic model reads
      (capaman_sim.model: RobotParameters.torque_limit). The continuous rating is thermal, a duty
      cycle over many motions, and is not held; one motion here lasts 0.25-1 s.
      4 N m against what the plans need (capaman evaluate and capaman replay, nominal model):
        initial trajectories, cases 1-5: peak 0.87 / 0.83 / 0.79 / 0.44 / 0.43 N m (x4.6 at least);
        their feedback-alone replays 0.97 / 0.92 / 0.88 / 0.45 / 0.44 N m;
        CMA-ES optima (N_p = 8 basis): peak 1.96-2.82 N m, their feedback-alone replays 2.26-3.25 N m:
        the servo's answer to the step in acceleration at the start overshoots the plan's peak by
        about 15 % (damping ratio 0.51), and 4 N m leaves room for it.
      The crank speeds of the plans (at most 7.4 rad/s) are far below the no-load speed. The
      gearbox's reflected rotor inertia (a few 1e-4 kg m^2) would be the crank joints' armature,
      left at 0 like the paper's model (the reader accepts any armature there).
    -->
    <motor name="motor_1" joint="crank_1" forcerange="-4 4"/>
    <motor name="motor_2" joint="crank_2" forcerange="-4 4"/>
    <motor name="motor_3" joint="crank_3" forcerange="-4 4"/>
  </actuator>

  <keyframe>
    <!-- Home: alpha = 90 deg on every leg, platform level at P = (0, 0, 0.13). -->
    <key name="home" qpos="1.5707963267948966 -1.5707963267948966 0 1.5707963267948966
                           1.5707963267948966 -1.5707963267948966 0 1.5707963267948966
                           1.5707963267948966 -1.5707963267948966 0 1.5707963267948966
                           0 0 0.13 1 0 0 0"/>
  </keyframe>
</mujoco>
