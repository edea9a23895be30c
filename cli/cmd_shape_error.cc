// `mvpose shape-error A B`: the model vertex error between two body shapes.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "commands.h"
#include "mvpose/adapt/anthropometry.h"
#include "mvpose/adaptation.h"
#include "mvpose/sq/body.h"
#include "mvpose/sq/metrics.h"

namespace mvpose::cli {
namespace {

struct ShapeErrorArgs {
  std::string a;
  std::string b;
};

sq::BodyShape LoadShape(const std::string& spec) {
  if (spec == "generic") return sq::BodyShape::Generic();
  const std::filesystem::path path(spec);
  if (!std::filesystem::exists(path)) {
    throw std::runtime_error(spec +
                             ": no such body shape file (expected a JSON file or `generic`)");
  }
  // ReadBodyShape names the file in its errors (unreadable, not JSON, a
  // missing or invalid field).
  return sq::ReadBodyShape(path);
}

// Each shape under the anthropometric prior of the shape fit (S9): the
// standard score of every body dimension, the Mahalanobis distance of each
// group (no cost below the threshold) and E_p,shape.
std::string PriorTable(const std::vector<std::pair<std::string, sq::BodyShape>>& shapes) {
  const adapt::ShapePrior prior = adapt::ShapePrior::AnsurIIMale();
  std::string out = "| under the prior of the fit (ANSUR II men, (S9)) |";
  std::string rule = "|---|";
  for (const auto& named : shapes) {
    out += " " + named.first + " |";
    rule += "---|";
  }
  out += "\n" + rule + "\n";
  char buf[96];
  std::vector<adapt::AnthropometricVector> dims;
  std::vector<adapt::ShapePenaltyTerms> terms(shapes.size());
  for (std::size_t k = 0; k < shapes.size(); ++k) {
    dims.push_back(adapt::AnthropometricDimensions(shapes[k].second));
    adapt::ShapePenalty(prior, shapes[k].second, nullptr, &terms[k]);
  }
  for (int i = 0; i < adapt::kNumAnthropometricDims; ++i) {
    out += "| " + std::string(adapt::AnthropometricDimensionName(i)) + ", SD from the mean |";
    const double sd = std::sqrt(prior.covariance(i, i));
    for (const auto& y : dims) {
      std::snprintf(buf, sizeof buf, " %+.1f |", (y[i] - prior.mean[i]) / sd);
      out += buf;
    }
    out += "\n";
  }
  for (std::size_t g = 0; g < adapt::kAnthropometricGroups.size(); ++g) {
    std::snprintf(buf, sizeof buf, "| %s: Mahalanobis distance (no cost below %.1f) |",
                  std::string(adapt::kAnthropometricGroups[g].name).c_str(), prior.threshold);
    out += buf;
    for (const auto& t : terms) {
      std::snprintf(buf, sizeof buf, " %.1f |", t.mahalanobis[g]);
      out += buf;
    }
    out += "\n";
  }
  out += "| E_p,shape (Gaussians + boxes) |";
  for (const auto& t : terms) {
    std::snprintf(buf, sizeof buf, " %.2f |", t.total());
    out += buf;
  }
  return out + "\n";
}

}  // namespace

CLI::App* AddShapeErrorCommand(CLI::App& app, Runner* run) {
  auto args = std::make_shared<ShapeErrorArgs>();
  CLI::App* cmd = app.add_subcommand(
      "shape-error",
      "Model vertex error between two body shapes (method/superquadric.md (Q11)): the mean\n"
      "distance between corresponding surface vertices (a fixed 10-degree (u, v) grid per part)\n"
      "with both shapes in the canonical pose (upright, arms stretched laterally, legs straight).\n"
      "Prints the error over the 9 upper-body parts (Q11, as in the reference's Table 5.5) and\n"
      "over all 15 parts, in cm, then the body dimensions of both (limb lengths, head and torso\n"
      "extents, cm) and how far each lies from the anthropometric prior of the shape fit\n"
      "(standard scores, the Mahalanobis distance per group and the penalty E_p,shape of (S9)).\n"
      "A shape is a body shape JSON file (as written by\n"
      "`mvpose adapt`) or the word `generic` for the built-in generic model.");
  cmd->add_option("a", args->a, "First shape: a body shape JSON file or `generic`")->required();
  cmd->add_option("b", args->b, "Second shape: a body shape JSON file or `generic`")->required();
  *run = [args]() {
    const sq::BodyShape a = LoadShape(args->a);
    const sq::BodyShape b = LoadShape(args->b);
    const double upper = sq::ModelVertexError(a, b);
    const double full = adapt::ShapeVertexError(a, b);
    std::printf("model vertex error, upper body (9 parts): %.2f cm\n", 100 * upper);
    std::printf("model vertex error, full body (15 parts): %.2f cm\n", 100 * full);
    std::printf("\n%s", BodyDimensionsTable({{args->a, a}, {args->b, b}}).c_str());
    std::printf("\n%s", PriorTable({{args->a, a}, {args->b, b}}).c_str());
    return 0;
  };
  return cmd;
}

}  // namespace mvpose::cli
