"""Settings of the vision pipeline, with their units. One frozen dataclass so a run is reproducible."""

from __future__ import annotations

from dataclasses import dataclass, field

from kinograph.vision.depth import DepthConfig


@dataclass(frozen=True)
class VisionConfig:
    """Every knob of :func:`kinograph.vision.perceive`. Distances in metres, image sizes in pixels.

    Features / tracking
      work_size:        (width, height): larger frames are downscaled (aspect kept) to fit before
                        tracking, so that the pixel settings below (tuned at 640×480) mean the same
                        part of the view at any resolution; (0, 0) = track at the input's size.
      detector:         ``"shi-tomasi"`` (default), ``"fast"`` or ``"orb"`` corner detector.
      max_features:     cap on simultaneously tracked features (bounds time and memory).
      min_distance:     minimum pixel spacing between features.
      redetect_every:   re-detect in emptied regions every this many frames (also when the
                        number of live features falls below ``redetect_fraction * max_features``).
      redetect_fraction: see above.
      grid:             (columns, rows) of the detection grid: each cell is refilled to its share.
      klt_window:       KLT window side in pixels; klt_levels: pyramid levels above the base.
      fb_max_error:     forward–backward round-trip error above which a track is cut, pixels.
      quality_level:    a corner is kept if its response is at least this fraction of the strongest
                        response in its grid cell (per-cell, so weak textures are not starved).
    Lifting to 3-D
      min_depth, max_depth: valid depth range, metres.
      edge_threshold:   a feature is rejected when the valid depths in its 5×5 neighbourhood span
                        more than ``edge_threshold + edge_relative * z`` metres (depth edges).
      max_jump:         a trajectory is cut where its 3-D point moves more than this (m per
                        frame, + depth noise) — a feature that slid across a depth edge.
      depth_mean_radius: a feature's depth is the trimmed mean of the raw readings in a
                        (2r+1)² window (0 = the median of the 5×5-median-filtered image); the mean
                        of dithered, disparity-quantised readings resolves depth below the step.
      tag_margin:       pixels of dilation around the tag mask inside which features are dropped.
    Clustering
      max_trajectories: number of trajectories sampled for the pairwise affinity (O(N²)).
      max_keyframes:    frames (evenly spaced) on which the affinity is evaluated.
      min_track_frames: trajectories with fewer 3-D samples are ignored.
      min_common:       keyframes two trajectories must share for their affinity to count.
      rigid_tolerance:  std of a pair's 3-D distance (m) below which the pair is called rigid;
                        clusters merge while their mean (clipped) std stays below it.
      min_cluster_size: clusters with fewer trajectories are noise.
      static_tolerance: a trajectory whose 90th-percentile displacement relative to the dominant
                        (background) motion stays below this + 3·σ(z) is static background.
      slide_isotropy, slide_tolerance, camera_rotation, camera_translation: when the camera
                        moves (the background's peak rotation ≥ camera_rotation rad, or a static
                        point 2 m ahead moves ≥ camera_translation m), a moving trajectory on a
                        straight edge (structure-tensor λ_min/λ_max < slide_isotropy) whose image
                        offset from where a static point would be stays along that edge (within
                        slide_tolerance px + 10 % of the offset) is a static point KLT let slide
                        along the edge (the aperture problem): it is not clustered (0 = off).
      motion_scale, min_weight: a rigid-looking pair counts as full evidence once its relative
                        vector changed by motion_scale metres (it was seen moving); a pair that
                        stayed still counts min_weight (see clustering.py).
      refine_rounds:    rounds of motion-based merging and re-assignment after the pose tracks
                        (kinograph.vision.refine; 0 = off).
      join_fragments:   join parts seen at different times that share one joint
                        (kinograph.vision.fragments).
    Parts
      min_motion:       a cluster whose pose moves less than this (m at its centroid, and
                        ``min_rotation`` rad) relative to the background is merged into it.
      min_part_trajectories: clusters with fewer (trimmed) trajectories are not parts.
      min_seen_fraction: clusters whose pose is known in fewer than this fraction of the frames
                        are short-lived (the hand) and not parts.
      max_joint_ratio:  a part whose best 1-DOF joint (to the static scene or another part) leaves
                        a position error above this many times its own frame-to-frame pose
                        noise moves freely (an arm segment) and is rejected (0 = off).
      joint_noise_floor: (m) that pose noise is taken as at least this, so a joint may always
                        miss a part by max_joint_ratio × this (4.8 mm): a smooth track of few
                        features (a microwave door's 10) is not a free body for missing its
                        hinge by 4.6 mm; the arm segments of the same videos miss theirs by 15-21 mm.
      split_free_bodies: before rejecting such a part, try to split off the hand mixed into it
                        (pipeline.split_free_body) and keep the jointed piece.
      latent_chains:    a part that no 1-DOF joint explains but whose motion is a sequence of
                        1-DOF phases between rests (a black monitor's screen: swivelled, lifted,
                        tilted) is kept, with the links of that serial chain nobody saw as parts of
                        their own (kinograph.kinematics.chain; pipeline.latent_links).
      depth_bodies:     also find moving surfaces in the depth images alone (a black screen, a
                        bicycle's thin frame: no texture to track), kinograph.vision.depth with the
                        settings ``depth``, and add those that add to the feature parts
                        (pipeline.add_depth_parts); depth_joint_error (m): a depth body's best
                        1-DOF joint to the static scene must miss it by at most this.
      split_articulated: split off a sub-body whose trajectories all step at one time under the
                        part's motion and that articulates on the rest while it holds still (a
                        backrest reclined on its seat; pipeline.split_articulated).
      reject_rigid:     reject a part whose BIC-best model relative to the static scene is rigid
                        (pipeline.rigid_to_scene): it moved by more than min_motion only in noise.
      min_motion_snr:   reject a part whose motion (95th-percentile displacement of its reference
                        point) is below this many times its frame-to-frame pose noise
                        (pipeline.pose_jitter): a cluster of noisy far points whose pose wanders
                        as its members come and go (0 = off).
      min_member_snr:   reject a part whose member trajectories move, in the median, less than
                        this many times their own frame-to-frame noise
                        (pipeline.member_motion_snr; 0 = off).
      min_depth_readable: reject a part whose trajectories, in the median, have a 3-D reading in
                        less than this fraction of the frames between their first and last one
                        (pipeline.depth_readable; the lift refuses a depth edge under the KLT
                        window): features on occlusion boundaries — background corners at a thin
                        part's outline, or that thin part's own outline, left to the depth
                        tracker (so only with depth_bodies on; 0 = off).
      max_residual:     clusters whose median per-frame rigid-fit RMS exceeds it (m) are non-rigid
                        (the hand/arm) and rejected.
      min_attached_ratio, hand_radius (m), hand_rotation (rad): hand/arm rejection rules, see
                        docs/vision.md.
      contour_gap:      (m) a part's trajectory that sits in the image among the part's other
                        features but this far behind them (their median depth) is a background
                        corner its edge drags along (vision.pipeline.contour_members; 0 = off).
      entry_exit_speed: (m/s; a rotation counts at 0.2 m from its axis) a part that appears after
                        the first frames and vanishes before the last ones, moving faster than
                        this over its first and its last 5 seen frames, is the arm (0 = off).
      line_width, line_axis_angle (rad), line_lag: a part whose features lie on a line (the
                        second principal spread of their positions below line_width m) parallel
                        to the axis of its position-only revolute fit (within line_axis_angle)
                        cannot show its rotation about that line (a refrigerator door's handle
                        turning about the parallel hinge); if its orientation turned by less than
                        line_lag of that arc's angle, its track is reported position-only
                        (orientations None) and fitted on positions (line_width 0 = off).
      ransac_iterations, ransac_threshold (m): Kabsch-RANSAC per frame; a feature at depth z is an
                        inlier within ransac_threshold + 3·√2·σ(z).
      depth_sigma0, depth_sigma2: noise model of a lifted feature, σ(z) = σ0 + σ2·z² metres
                        (after the 5×5 median); scales RANSAC and clustering tolerances.
      max_pose_tracks:  a cluster's pose is estimated from at most this many of its
                        trajectories (a seeded random subset, ∝ length).
      max_background_tracks: the same for the static background (and the dominant motion that
                        finds it) when the camera moves: its background trajectories are
                        short-lived, and 150 of them leave mid-video frames with a handful of
                        features (a static camera keeps max_pose_tracks).
      rotation_prior_radius: (m) each frame's rotation is regularised towards its neighbour's as
                        if an isotropic cloud of this spread moved with it (0 = off): the rotation
                        about a line of collinear features (a drawer's handle) is unobservable.
      min_inliers:      a frame's pose is valid only with at least this many inlier features.
      max_pose_gap:     (frames; 0 = off, the default) a frame more than this many frames from
                        every frame already posed is registered only if the features it shares
                        with them span more than a line (second principal spread ≥ line_width / 2):
                        about a line (a door seen only by its hinge edge while it swings out of
                        view) the rotation is unobservable, and the prior carries the pose from
                        before the gap over — wrong for a door, right for a drawer's handle, so
                        off by default (docs/vision.md, "No pose carried across a gap on a line").
    Scene
      estimate_up:      estimate the scene's vertical from the first depth image
                        (kinograph.vision.gravity); the joint models then also try axes held
                        parallel / perpendicular to it (FitConfig.up).
    seed: RANSAC and trajectory sampling randomness.
    """

    work_size: tuple[int, int] = (640, 480)
    detector: str = "shi-tomasi"
    max_features: int = 400
    min_distance: int = 7
    redetect_every: int = 5
    redetect_fraction: float = 0.8
    grid: tuple[int, int] = (16, 12)
    klt_window: int = 15
    klt_levels: int = 3
    fb_max_error: float = 1.0
    quality_level: float = 0.01
    min_depth: float = 0.1
    max_depth: float = 8.0
    edge_threshold: float = 0.02
    edge_relative: float = 0.03
    tag_margin: int = 6
    depth_mean_radius: int = 3
    max_jump: float = 0.04
    max_trajectories: int = 400
    max_keyframes: int = 120
    min_track_frames: int = 8
    min_common: int = 5
    rigid_tolerance: float = 0.006
    min_cluster_size: int = 6
    refine_rounds: int = 2
    join_fragments: bool = True
    static_tolerance: float = 0.015
    slide_isotropy: float = 0.2
    slide_tolerance: float = 1.0
    camera_rotation: float = 0.0131  # 0.75°
    camera_translation: float = 0.016
    motion_scale: float = 0.05
    min_weight: float = 0.1
    min_part_trajectories: int = 7
    min_seen_fraction: float = 0.2
    max_joint_ratio: float = 6.0
    joint_noise_floor: float = 0.0008
    split_free_bodies: bool = True
    latent_chains: bool = True
    depth_bodies: bool = True
    depth_joint_error: float = 0.005
    depth: DepthConfig = field(default_factory=DepthConfig)
    split_articulated: bool = True
    reject_rigid: bool = True
    min_motion_snr: float = 10.0
    min_member_snr: float = 15.0
    min_depth_readable: float = 0.6
    min_motion: float = 0.02
    min_rotation: float = 0.05
    max_residual: float = 0.012
    min_attached_ratio: float = 0.5
    hand_radius: float = 0.15
    hand_rotation: float = 0.15
    entry_exit_speed: float = 0.15
    contour_gap: float = 0.5
    line_width: float = 0.04
    line_axis_angle: float = 0.436  # 25°
    line_lag: float = 0.75
    ransac_iterations: int = 40
    max_pose_tracks: int = 150
    max_background_tracks: int = 1000
    ransac_threshold: float = 0.01
    depth_sigma0: float = 0.0005
    depth_sigma2: float = 0.0005
    min_inliers: int = 4
    max_pose_gap: int = 0
    rotation_prior_radius: float = 0.02
    estimate_up: bool = True
    seed: int = 0
