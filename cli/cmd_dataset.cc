// `mvpose dataset import|info`.
#include <array>
#include <cstdio>
#include <iostream>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "commands.h"
#include "mvpose/dataset.h"
#include "mvpose/dataset_import.h"

namespace mvpose::cli {
namespace {

struct ImportArgs {
  std::vector<std::string> calibration;
  std::vector<std::string> inputs;
  std::string out;
  int frames = 0;
  double fps = 0;
  std::string size;
  std::string units = "m";
  bool ignore_k3 = false;
  bool overwrite = false;
};

// "m", "mm", "cm" or a number of metres.
double ParseUnits(const std::string& s) {
  if (s == "m") return 1.0;
  if (s == "cm") return 0.01;
  if (s == "mm") return 0.001;
  size_t used = 0;
  double v = 0;
  try {
    v = std::stod(s, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != s.size() || !(v > 0)) {
    throw std::invalid_argument("--units: expected m, cm, mm or a number of metres, got \"" + s +
                                "\"");
  }
  return v;
}

std::array<int, 2> ParseSize(const std::string& s) {
  int w = 0, h = 0;
  char x = 0, extra = 0;
  if (std::sscanf(s.c_str(), "%d%c%d%c", &w, &x, &h, &extra) != 3 || (x != 'x' && x != 'X') ||
      w <= 0 || h <= 0) {
    throw std::invalid_argument("--size: expected WIDTHxHEIGHT in pixels (e.g. 1280x720), got \"" +
                                s + "\"");
  }
  return {w, h};
}

}  // namespace

CLI::App* AddDatasetCommand(CLI::App& app, Runner* run) {
  CLI::App* cmd = app.add_subcommand(
      "dataset",
      "Dataset folders (docs/datasets.md): import recordings, show and check a dataset.");
  cmd->require_subcommand(1);

  // --- import ---
  auto args = std::make_shared<ImportArgs>();
  CLI::App* import = cmd->add_subcommand(
      "import",
      "Make a dataset folder from per-camera image folders or video files.\n"
      "Each CAM is a folder of images (.png .jpg .jpeg .bmp .tif .tiff, natural name order)\n"
      "or a video file; CAM arguments map to the calibration's cameras in order. Frames\n"
      "are renumbered from 0 and written as PNG under the calibration's camera names.\n"
      "A failed import leaves no dataset.json.");
  import
      ->add_option(
          "--calibration", args->calibration,
          "Calibration: mvpose JSON, or OpenCV FileStorage .yml/.yaml/.xml (one file with all\n"
          "cameras, or the option repeated with one file per camera, in camera order)")
      ->required()
      ->allow_extra_args(false)
      ->take_all()
      ->check(CLI::ExistingFile);
  import->add_option("--out", args->out, "Output dataset folder")->required();
  import
      ->add_option("cameras", args->inputs,
                   "Per-camera inputs CAM0 CAM1 ... (image folder or video file)")
      ->required()
      ->check(CLI::ExistingPath);
  import->add_option("--frames", args->frames, "Import only the first N frames of each input")
      ->check(CLI::PositiveNumber);
  import->add_option("--fps", args->fps, "Frame rate (default: the first video's, else 20)")
      ->check(CLI::PositiveNumber);
  import->add_option(
      "--size", args->size,
      "Image size WIDTHxHEIGHT for OpenCV calibrations without image_width/image_height\n"
      "(default: each input's first frame)");
  import
      ->add_option("--units", args->units,
                   "Unit of T/tvec in OpenCV calibrations: m, cm, mm or a number of metres")
      ->capture_default_str();
  import->add_flag("--ignore-k3", args->ignore_k3,
                   "Drop nonzero distortion coefficients beyond k1 k2 p1 p2 (with a warning)\n"
                   "instead of refusing the calibration");
  import->add_flag("--overwrite", args->overwrite, "Replace a dataset already in --out");

  // --- info ---
  auto info_dir = std::make_shared<std::string>();
  auto no_check = std::make_shared<bool>(false);
  CLI::App* info = cmd->add_subcommand(
      "info",
      "Print a dataset's summary and check that every image (and mask, and background\n"
      "plate) is present, decodable and of the calibrated size; exit status 1 if not.");
  info->add_option("dir", *info_dir, "Dataset folder")->required();
  info->add_flag("--no-check", *no_check, "Only print the summary");

  *run = [import, info, args, info_dir, no_check]() {
    if (*import) {
      DatasetImportOptions options;
      for (const std::string& c : args->calibration) options.calibration_files.emplace_back(c);
      for (const std::string& i : args->inputs) options.inputs.emplace_back(i);
      options.out_dir = args->out;
      options.calibration_units_in_metres = ParseUnits(args->units);
      options.ignore_higher_distortion = args->ignore_k3;
      if (!args->size.empty()) options.image_size = ParseSize(args->size);
      if (args->frames > 0) options.frames = args->frames;
      if (args->fps > 0) options.fps = args->fps;
      options.overwrite = args->overwrite;
      const DatasetImportSummary summary = ImportDataset(
          options, [](int done, int total) { ProgressBar("importing frames", done, total); });
      std::cout << summary.Report();
      return 0;
    }
    if (*info) {
      const Dataset dataset = Dataset::Open(*info_dir);
      std::cout << dataset.Summary();
      if (*no_check) return 0;
      const DatasetCheck check = CheckDataset(
          dataset, [](int done, int total) { ProgressBar("checking images", done, total); });
      if (check.ok()) {
        std::cout << "check: " << check.images_checked << " images"
                  << (check.masks_checked ? " and " : "")
                  << (check.masks_checked ? std::to_string(check.masks_checked) + " masks"
                                          : std::string())
                  << (check.backgrounds_checked
                          ? ", " + std::to_string(check.backgrounds_checked) + " background plates"
                          : std::string())
                  << " present and of the calibrated size";
        if (dataset.HasGroundTruth())
          std::cout << "; ground truth readable (" << check.ground_truth_frames << " frames)";
        std::cout << "\n";
        return 0;
      }
      constexpr size_t kShown = 20;
      std::cout << "check: " << check.problems.size() << " problem(s):\n";
      for (size_t i = 0; i < check.problems.size() && i < kShown; ++i)
        std::cout << "  " << check.problems[i] << "\n";
      if (check.problems.size() > kShown)
        std::cout << "  ... and " << check.problems.size() - kShown << " more\n";
      return 1;
    }
    return 2;
  };
  return cmd;
}

}  // namespace mvpose::cli
