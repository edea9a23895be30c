#include <map>
#include <mutex>
#include <cstdio>
#include <iostream>
#include <string>

#include <unistd.h>

#include "commands.h"

namespace mvpose::cli {

void Progress(const std::string& message) { std::cerr << "mvpose: " << message << std::endl; }

void ProgressBar(const std::string& label, int done, int total) {
  static const bool tty = ::isatty(STDERR_FILENO) != 0;
  if (total <= 0) return;
  if (!tty) {
    // Log files get a line per 10 % step reached instead of a redrawn bar
    // (counts may advance in chunks, so steps are tracked per label).
    static std::mutex mutex;
    static std::map<std::string, int> last_decile;
    std::lock_guard<std::mutex> lock(mutex);
    const int decile = static_cast<int>(10L * done / total);
    auto it = last_decile.find(label);
    if (done == 0 || it == last_decile.end() || decile > it->second || (done == total && it->second < 10)) {
      last_decile[label] = done == total ? 10 : decile;
      std::cerr << "mvpose: " << label << " " << done << "/" << total << std::endl;
    }
    return;
  }
  constexpr int kWidth = 30;
  const int filled = static_cast<int>(static_cast<long>(kWidth) * done / total);
  std::fprintf(stderr, "\rmvpose: %s [%.*s%*s] %d/%d", label.c_str(), filled,
               "##############################", kWidth - filled, "", done, total);
  if (done == total) std::fputc('\n', stderr);
  std::fflush(stderr);
}

}  // namespace mvpose::cli
