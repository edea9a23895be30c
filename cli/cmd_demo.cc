#include <chrono>
#include <iostream>

#include "commands.h"
#include "mvpose/demo.h"

namespace mvpose::cli {

CLI::App* AddDemoCommand(CLI::App& app, Runner* run) {
  auto options = std::make_shared<DemoOptions>();
  auto no_images = std::make_shared<bool>(false);
  auto no_scene = std::make_shared<bool>(false);
  CLI::App* cmd = app.add_subcommand(
      "demo",
      "Run what mvpose can do today on embedded data: pose the generic body model,\n"
      "render its silhouettes in the three cameras of the reference rig with the\n"
      "Embree ray caster, and write overlays (PNG) and a summary (summary.json).\n"
      "Then generate a short synthetic scene (OUT/scene/, a dataset as written by\n"
      "`mvpose synth`, at 390x290) and draw its ground truth on the images\n"
      "(OUT/scene-overlays/: every 5th frame as PNG, all frames as overlay.mp4 if\n"
      "OpenCV can encode MP4), and print the scene's summary. Finally recover the poses of\n"
      "every 8th frame of the scene with a tiny exemplar tree (built and trained on its own\n"
      "synthetic training scenes on the first run, cached in OUT/tree/), write OUT/poses.jsonl\n"
      "and OUT/recovery-overlays/, and print the per-stage errors and the `mvpose eval` table.\n"
      "Then track the first frames (detections only, with predictions, and the PAPF baseline)\n"
      "and print their errors; finally the three-step procedure: adapt the body shape to the\n"
      "tracked poses (OUT/shape.json) and track the same frames again with it.");
  cmd->add_option("--out", options->out_dir, "Output folder")->capture_default_str();
  cmd->add_option("--spacing", options->mesh_spacing, "Vertex spacing of the part meshes in metres")
      ->capture_default_str();
  cmd->add_option("--repeats", options->timing_repeats, "Repetitions of each timed query")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  cmd->add_flag("--no-images", *no_images, "Write only summary.json (and the scene, unless --no-scene)");
  cmd->add_option("--frames", options->scene_frames, "Frames of the synthetic scene")
      ->capture_default_str()
      ->check(CLI::Range(1, 10000));
  cmd->add_flag("--no-scene", *no_scene, "Skip the synthetic scene and its overlays");
  auto no_recover = std::make_shared<bool>(false);
  cmd->add_flag("--no-recover", *no_recover, "Skip the pose recovery on the scene");
  cmd->add_option("--tree", options->tree, "Use this exemplar tree (with its likelihoods) instead of a tiny one")
      ->check(CLI::ExistingFile);
  cmd->add_option("--track-frames", options->track_frames,
                  "Track the first N frames: detections only, with predictions, and the PAPF baseline (0 = skip)")
      ->capture_default_str();
  auto no_adapt = std::make_shared<bool>(false);
  cmd->add_flag("--no-adapt", *no_adapt, "Skip the shape adaptation after tracking");
  cmd->add_option("--recover-step", options->recover_step, "Recover every n-th frame")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  *run = [options, no_images, no_scene, no_recover, no_adapt]() {
    options->adapt = !*no_adapt;
    options->write_images = !*no_images;
    options->scene = !*no_scene;
    options->recover = !*no_recover;
    const auto t0 = std::chrono::steady_clock::now();
    const DemoSummary summary = RunDemo(*options, Progress);
    std::cout << summary.Report();
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::cout << "\nwrote " << summary.written_files.size() << " files to "
              << options->out_dir.string()
              << " (overview.png: every pose in every camera; summary.json: joints and timings"
              << (summary.has_scene ? "; scene/: the synthetic dataset; scene-overlays/: its ground truth drawn"
                                    : "")
              << ") in " << seconds << " s\n";
    return 0;
  };
  return cmd;
}

}  // namespace mvpose::cli
