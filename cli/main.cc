// The `mvpose` command line: argument parsing, progress and calls into
// libmvpose. Logic a library user would want lives in the libraries.
#include <cstdlib>
#include <exception>
#include <fstream>
#include <iostream>
#include <string>
#include <vector>

#include "commands.h"

#if defined(__linux__) && defined(__GLIBC__)
#include <unistd.h>
#endif

#ifndef MVPOSE_VERSION
#define MVPOSE_VERSION "unknown"
#endif

namespace {

// Large fresh allocations (the leaf DT cache reaches gigabytes, the match
// lists hundreds of megabytes) cost a page fault per 4 KiB on first touch,
// which on virtual machines is a large part of a frame (docs/performance.md).
// glibc (2.35 and later) backs its heaps with transparent huge pages when the
// tunable glibc.malloc.hugetlb=1 is set; tunables are read at start-up only,
// so the command re-executes itself once with it added. MVPOSE_HUGEPAGES=0
// turns this off; nothing happens where THP is disabled or exec fails.
void ReexecWithHugePages(char** argv) {
#if defined(__linux__) && defined(__GLIBC__)
  const char* off = std::getenv("MVPOSE_HUGEPAGES");
  if (off && std::string(off) == "0") return;
  const char* tunables = std::getenv("GLIBC_TUNABLES");
  const std::string current = tunables ? tunables : "";
  if (current.find("glibc.malloc.hugetlb") != std::string::npos) return;  // set (also after our own exec)
  std::ifstream thp("/sys/kernel/mm/transparent_hugepage/enabled");
  std::string mode;
  if (!std::getline(thp, mode) || mode.find("[never]") != std::string::npos) return;
  const std::string value = current.empty() ? "glibc.malloc.hugetlb=1" : current + ":glibc.malloc.hugetlb=1";
  if (setenv("GLIBC_TUNABLES", value.c_str(), 1) != 0) return;
  execv("/proc/self/exe", argv);
  // exec failed: go on without huge pages (and without re-trying).
#else
  (void)argv;
#endif
}

}  // namespace

int main(int argc, char** argv) {
  ReexecWithHugePages(argv);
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
