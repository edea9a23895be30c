// `mvpose demo`: what the library can do end to end today, on embedded data
// only (no files needed). It poses the generic body model in a few poses,
// renders its silhouettes in the cameras of the reference rig with the
// Embree ray caster, and writes overlays and a summary. Then it generates a
// short synthetic scene (synth.h) into OUT/scene/ and draws its ground
// truth on the images (overlay.h) into OUT/scene-overlays/.
#pragma once

#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "mvpose/evaluation.h"
#include "mvpose/overlay.h"
#include "mvpose/papf.h"
#include "mvpose/pipeline.h"
#include "mvpose/training.h"
#include "mvpose/sq/kinematics.h"
#include "mvpose/synth.h"

namespace mvpose {

struct DemoOptions {
  std::filesystem::path out_dir = "mvpose-demo";
  double mesh_spacing = 0.01;  // metres, vertex spacing of the part meshes
  int timing_repeats = 50;     // repetitions per timed query
  bool write_images = true;
  // The synthetic scene: generated with the default generator settings
  // except the frame count and the image size (scene_width x scene_height,
  // smaller than the reference rig's 780 x 580 to keep the demo fast).
  bool scene = true;
  int scene_frames = 40;
  int scene_width = 390;
  int scene_height = 290;
  int scene_overlay_step = 5;  // ground-truth overlays of every n-th frame
  double scene_overlay_scale = 2.0;  // the overlays drawn at twice the scene's size
  bool scene_video = true;     // OUT/scene-overlays/overlay.mp4 of all frames, if OpenCV can
  int threads = 0;             // generator threads (0 = all cores)
  // Pose recovery on the scene (`mvpose run` in-process): with `tree` empty
  // a tiny-preset tree is built and trained on its own synthetic training
  // scenes (cached in OUT/tree/ for the next run), then every
  // recover_step-th frame is recovered and evaluated against the truth.
  bool recover = true;
  std::filesystem::path tree;
  int recover_step = 8;
  int train_scenes = 2;
  int train_frames = 18;
  // Tracking on the first track_frames frames of the scene (0 = off), with
  // fewer hypotheses per stage than `mvpose run` to keep the demo short:
  // detections only, detections + predictions (List Viterbi, one run) and
  // the PAPF baseline (papf_particles per layer, started from the truth).
  int track_frames = 12;
  int papf_particles = 100;
  // The three-step procedure (docs/adaptation.md §1) after tracking: adapt
  // the shape to the tracked poses (adapt_frames selected frames), write it
  // to OUT/shape.json, re-render the tree for it and track the same frames
  // again with it.
  bool adapt = true;
  int adapt_frames = 6;

  bool IsValid(std::string* why = nullptr) const;
};

struct DemoViewResult {
  std::string camera;
  int silhouette_pixels = 0;
  int outline_pixels = 0;
  Eigen::Vector4i roi = Eigen::Vector4i::Zero();  // x, y, width, height
  double silhouette_full_image_us = 0;            // every pixel of the image
  double outline_roi_us = 0;                      // coarse-to-fine outline in the ROI
  double render_roi_us = 0;                       // depth + part id in the ROI
  double visibility_us = 0;                       // visibility of surface points
  int visibility_points = 0;                      // surface points queried
  int visible_points = 0;                         // of them, seen by the camera
};

struct DemoPoseResult {
  std::string name;
  sq::FullBodyPose pose;
  sq::PosedBody body;
  double pose_update_us = 0;  // forward kinematics + instance update + commit
  std::vector<DemoViewResult> views;
};

struct DemoSummary {
  std::vector<DemoPoseResult> poses;
  int mesh_triangles = 0;
  double raycaster_build_ms = 0;
  std::vector<std::filesystem::path> written_files;
  bool has_scene = false;
  SynthSummary scene;             // if has_scene
  RenderSummary scene_overlays;   // if has_scene
  double scene_overlay_seconds = 0;
  bool has_recovery = false;
  std::string tree_description;
  TreeTrainingReport training;     // if the demo trained its tree
  bool trained = false;
  RunSummary run;
  EvaluationResult evaluation;
  double recovery_seconds = 0;
  bool has_tracking = false;
  EvaluationResult track_detections, track_predictions, track_papf;
  double tracking_seconds = 0, papf_seconds = 0;
  bool has_adaptation = false;
  std::vector<int> adapt_selected_frames;
  double vertex_error_generic_cm = 0, vertex_error_adapted_cm = 0;  // to the subject's shape
  EvaluationResult track_adapted;  // the same frames tracked with the adapted shape
  double adapt_seconds = 0, adapted_tracking_seconds = 0;

  // A human-readable table (joint positions and timings), then the scene's
  // summary if there is one.
  std::string Report() const;
};

// Progress messages ("rendering pose 2/5 ...") go to `progress` if set.
DemoSummary RunDemo(const DemoOptions& options,
                    const std::function<void(const std::string&)>& progress = {});

// The named poses the demo shows, standing on the ground (z = 0) of the
// reference rig's world near its meeting point.
std::vector<std::pair<std::string, sq::FullBodyPose>> DemoPoses(const sq::BodyShape& shape);

}  // namespace mvpose
