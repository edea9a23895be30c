// The `mvpose` command line: argument parsing, progress and calls into
// libmvpose. Logic a library user would want lives in the libraries.
#include <exception>
#include <iostream>
#include <string>
#include <vector>

#include "commands.h"

#ifndef MVPOSE_VERSION
#define MVPOSE_VERSION "unknown"
#endif

int main(int argc, char** argv) {
  CLI::App app{
      "mvpose: markerless 3D upper-body pose recovery from a few calibrated cameras,\n"
      "with a generic superquadric body model that adapts to each person.\n"
      "Run `mvpose <command> --help` for the options of a command."};
  app.set_version_flag("--version", std::string("mvpose ") + MVPOSE_VERSION);
  app.require_subcommand(1);

  std::vector<std::pair<CLI::App*, mvpose::cli::Runner>> commands;
  auto add = [&](CLI::App* (*adder)(CLI::App&, mvpose::cli::Runner*)) {
    mvpose::cli::Runner run;
    CLI::App* cmd = adder(app, &run);
    commands.emplace_back(cmd, std::move(run));
  };
  add(&mvpose::cli::AddDemoCommand);
#ifdef MVPOSE_HAVE_SYNTH_COMMAND
  add(&mvpose::cli::AddSynthCommand);
#endif
#ifdef MVPOSE_HAVE_DATASET_COMMAND
  add(&mvpose::cli::AddDatasetCommand);
#endif
#ifdef MVPOSE_HAVE_EVAL_COMMAND
  add(&mvpose::cli::AddEvalCommand);
#endif
#ifdef MVPOSE_HAVE_RENDER_COMMAND
  add(&mvpose::cli::AddRenderCommand);
#endif
#ifdef MVPOSE_HAVE_TREE_COMMAND
  add(&mvpose::cli::AddTreeCommand);
#endif
#ifdef MVPOSE_HAVE_RUN_COMMAND
  add(&mvpose::cli::AddRunCommand);
#endif
#ifdef MVPOSE_HAVE_MOTION_COMMAND
  add(&mvpose::cli::AddMotionCommand);
#endif
#ifdef MVPOSE_HAVE_ADAPT_COMMAND
  add(&mvpose::cli::AddAdaptCommand);
#endif
#ifdef MVPOSE_HAVE_SHAPE_ERROR_COMMAND
  add(&mvpose::cli::AddShapeErrorCommand);
#endif
#ifdef MVPOSE_HAVE_EXPERIMENT_COMMAND
  add(&mvpose::cli::AddExperimentCommand);
#endif

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }

  try {
    for (auto& [cmd, run] : commands) {
      if (*cmd) return run();
    }
  } catch (const std::exception& e) {
    std::cerr << "mvpose: error: " << e.what() << std::endl;
    return 1;
  }
  return 0;
}
