#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "commands.h"
#include "mvpose/atomic_file.h"
#include "mvpose/tracking/transition_model.h"

namespace mvpose::cli {
namespace {

struct MotionTrainArgs {
  std::vector<std::string> inputs;
  std::string out;
  tracking::TransitionTrainingOptions options;
};

// Files as given; folders contribute their *.bvh files (recursively), sorted.
std::vector<std::filesystem::path> ExpandInputs(const std::vector<std::string>& inputs) {
  std::vector<std::filesystem::path> files;
  for (const std::string& in : inputs) {
    const std::filesystem::path p(in);
    if (std::filesystem::is_directory(p)) {
      std::vector<std::filesystem::path> found;
      for (const auto& e : std::filesystem::recursive_directory_iterator(p)) {
        std::string ext = e.path().extension().string();
        std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
        if (e.is_regular_file() && ext == ".bvh") found.push_back(e.path());
      }
      std::sort(found.begin(), found.end());
      if (found.empty()) throw std::runtime_error(in + ": no .bvh files in this folder");
      files.insert(files.end(), found.begin(), found.end());
    } else if (std::filesystem::is_regular_file(p)) {
      files.push_back(p);
    } else {
      throw std::runtime_error(in + ": no such BVH file or folder");
    }
  }
  return files;
}

std::string Limits(const std::array<double, tracking::kNumConditionBins - 1>& l) {
  char buf[96];
  std::snprintf(buf, sizeof buf, "%.3f / %.3f / %.3f cm", l[0], l[1], l[2]);
  return buf;
}

}  // namespace

CLI::App* AddMotionCommand(CLI::App& app, Runner* run) {
  CLI::App* motion = app.add_subcommand(
      "motion", "Motion models learned from motion capture (the tracker's transition prior).");
  motion->require_subcommand(1);
  auto args = std::make_shared<MotionTrainArgs>();
  CLI::App* train = motion->add_subcommand(
      "train",
      "Learn the transition model of method/tracking.md (T4) from BVH motion capture: each clip\n"
      "is retargeted to the generic body model and resampled to --fps; the per-frame 3D\n"
      "displacements of the torso centre, shoulders, elbows (given the shoulder's bin) and\n"
      "wrists (given the elbow's bin), left and right pooled, become smoothed histogram\n"
      "densities; the conditioning bins are the quartiles of the data. Writes a small JSON\n"
      "file with the list of clips it was trained on.");
  train->add_option("bvh", args->inputs, "BVH files, or folders searched for *.bvh")->required();
  train->add_option("--out", args->out, "Output model (JSON)")->required();
  train->add_option("--fps", args->options.fps, "Frame rate of the model (Hz)")->capture_default_str();
  train->add_option("--bin-width", args->options.bin_width_cm, "Histogram bin width (cm)")
      ->capture_default_str();
  train->add_option("--max", args->options.max_cm, "Histogram support (cm per frame)")
      ->capture_default_str();
  train->add_option("--smoothing", args->options.smoothing_sigma_cm,
                    "Gaussian smoothing sigma of the histograms (cm; 0 = none)")
      ->capture_default_str();
  train->add_option("--floor", args->options.floor_weight,
                    "Weight of the uniform floor mixed into every density (0..1)")
      ->capture_default_str();
  *run = [args, train]() {
    if (!*train) return 2;
    std::string why;
    if (!args->options.IsValid(&why)) {
      std::cerr << "mvpose motion train: " << why << std::endl;
      return 2;
    }
    const std::vector<std::filesystem::path> files = ExpandInputs(args->inputs);
    Progress("training the motion model from " + std::to_string(files.size()) + " BVH file(s) at " +
             std::to_string(args->options.fps) + " Hz");
    const tracking::TransitionModel model = tracking::TrainTransitionModelFromBvh(
        files, args->options, [](int i, int n, const std::filesystem::path& p) {
          ProgressBar("retargeting " + p.filename().string(), i, n);
        });
    ProgressBar("retargeting", static_cast<int>(files.size()), static_cast<int>(files.size()));
    const std::string json = model.ToJson();
    WriteFileAtomically(args->out, json);
    const auto& prov = model.provenance();
    std::cout << "motion model: " << args->out << " (" << json.size() << " bytes)\n"
              << "  clips: " << prov.sources.size() << ", frames: " << prov.total_frames
              << ", frame pairs: " << prov.displacement_pairs << " at " << model.fps() << " Hz\n"
              << "  shoulder bins (elbow density): " << Limits(model.shoulder_limits_cm())
              << "  (reference 0.8 / 1.6 / 2.4 cm)\n"
              << "  elbow bins (wrist density):    " << Limits(model.elbow_limits_cm())
              << "  (reference 1.2 / 2.4 / 3.6 cm)\n";
    return 0;
  };
  return motion;
}

}  // namespace mvpose::cli
