// Shared helpers for the GoogleTest suites: Eigen matchers, central
// differences and seeded random numbers.
#pragma once

#include <atomic>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <iostream>
#include <random>
#include <string>

#include <Eigen/Core>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>

namespace mvpose::testing {

// EXPECT_THAT(a, EigenNear(b, 1e-9)): element-wise |a - b| <= tol, shapes equal.
MATCHER_P2(EigenNear, expected, tol, "") {
  if (arg.rows() != expected.rows() || arg.cols() != expected.cols()) {
    *result_listener << "shape " << arg.rows() << "x" << arg.cols() << " vs " << expected.rows()
                     << "x" << expected.cols();
    return false;
  }
  const double err = (arg - expected).cwiseAbs().maxCoeff();
  if (!(err <= tol)) {
    *result_listener << "max abs difference " << err << " > " << tol << "\nactual:\n"
                     << arg << "\nexpected:\n"
                     << expected;
    return false;
  }
  return true;
}

// Central-difference Jacobian of f: R^n -> R^m at x.
template <typename F>
Eigen::MatrixXd NumericJacobian(F&& f, const Eigen::VectorXd& x, double h = 1e-6) {
  const Eigen::VectorXd f0 = f(x);
  Eigen::MatrixXd J(f0.size(), x.size());
  for (int i = 0; i < x.size(); ++i) {
    Eigen::VectorXd xp = x, xm = x;
    xp[i] += h;
    xm[i] -= h;
    J.col(i) = (f(xp) - f(xm)) / (2 * h);
  }
  return J;
}

// Seed for randomised tests: MVPOSE_TEST_SEED overrides the default; the
// seed is printed so that a failure can be reproduced.
inline std::uint32_t TestSeed(std::uint32_t default_seed = 12345) {
  std::uint32_t seed = default_seed;
  if (const char* s = std::getenv("MVPOSE_TEST_SEED")) seed = static_cast<std::uint32_t>(std::stoul(s));
  std::cout << "[ seed     ] MVPOSE_TEST_SEED=" << seed << std::endl;
  return seed;
}

// A fresh directory per test (named after the suite, the test and the
// process), removed with everything in it when the test ends.
class TempDir {
 public:
  TempDir() {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    // A counter keeps two folders of one test (e.g. a fixture built inside
    // it and the test's own) apart.
    static std::atomic<int> counter{0};
    const std::string test =
        info ? std::string(info->test_suite_name()) + "_" + std::string(info->name()) : std::string("global");
    path_ = std::filesystem::temp_directory_path() /
            ("mvpose_" + test + "_" + std::to_string(::getpid()) + "_" + std::to_string(counter++));
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

inline std::string ReadText(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

inline void WriteText(const std::filesystem::path& p, const std::string& text) {
  std::ofstream out(p, std::ios::binary);
  out << text;
}

// The message of the std::runtime_error thrown by f, or a marker that a
// matcher on the message cannot mistake for one.
template <typename F>
std::string RuntimeErrorOf(F&& f) {
  try {
    f();
  } catch (const std::runtime_error& e) {
    return e.what();
  } catch (const std::exception& e) {
    return std::string("<wrong exception type> ") + e.what();
  }
  return "<no exception>";
}

}  // namespace mvpose::testing
