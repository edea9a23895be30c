// Subcommands of the `mvpose` program. Each Add*Command registers its
// options on `app` and returns the subcommand; `run` is set to the function
// that main() calls when the subcommand is selected (it returns the exit
// status; exceptions are reported by main()).
#pragma once

#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "mvpose/pipeline.h"

namespace mvpose::cli {

using Runner = std::function<int()>;

CLI::App* AddDemoCommand(CLI::App& app, Runner* run);
CLI::App* AddSynthCommand(CLI::App& app, Runner* run);
CLI::App* AddDatasetCommand(CLI::App& app, Runner* run);
CLI::App* AddEvalCommand(CLI::App& app, Runner* run);
CLI::App* AddRenderCommand(CLI::App& app, Runner* run);
CLI::App* AddTreeCommand(CLI::App& app, Runner* run);
CLI::App* AddRunCommand(CLI::App& app, Runner* run);
CLI::App* AddMotionCommand(CLI::App& app, Runner* run);
CLI::App* AddAdaptCommand(CLI::App& app, Runner* run);
CLI::App* AddShapeErrorCommand(CLI::App& app, Runner* run);
CLI::App* AddExperimentCommand(CLI::App& app, Runner* run);

// Progress messages on stderr ("mvpose: ..."), and an in-place progress bar
// when stderr is a terminal.
void Progress(const std::string& message);
void ProgressBar(const std::string& label, int done, int total);

// The recogniser configuration of --config FILE (may be empty) with the
// --set key=value overrides applied in order.
PipelineConfig LoadPipelineConfig(const std::string& config_file, const std::vector<std::string>& sets);
// $MVPOSE_SHARED_DIR (the folder holding data/mocap), or empty.
std::filesystem::path DefaultSharedDir();

}  // namespace mvpose::cli
