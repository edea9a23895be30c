// Option handling shared by several subcommands.
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "commands.h"

namespace mvpose::cli {

PipelineConfig LoadPipelineConfig(const std::string& config_file, const std::vector<std::string>& sets) {
  PipelineConfig config;
  if (!config_file.empty()) {
    std::ifstream in(config_file);
    if (!in) throw std::runtime_error(config_file + ": cannot read the configuration");
    std::stringstream text;
    text << in.rdbuf();
    config = PipelineConfig::FromJson(text.str(), config_file);
  }
  for (const std::string& kv : sets) {
    const auto eq = kv.find('=');
    if (eq == std::string::npos || eq == 0) throw std::invalid_argument("--set expects key=value, got \"" + kv + "\"");
    config.Set(kv.substr(0, eq), kv.substr(eq + 1));
  }
  return config;
}

std::filesystem::path DefaultSharedDir() {
  if (const char* env = std::getenv("MVPOSE_SHARED_DIR")) return env;
  return {};
}

}  // namespace mvpose::cli
