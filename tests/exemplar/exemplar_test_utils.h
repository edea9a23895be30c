// Shared fixtures for the libexemplar suites: the tiny preset's tree (built
// once per test binary) and synthetic frames of a rendered exemplar.
#pragma once

#include <chrono>
#include <cstdint>
#include <iostream>
#include <limits>
#include <memory>
#include <random>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "mvpose/exemplar/distributions.h"
#include "mvpose/exemplar/exemplar_renderer.h"
#include "mvpose/exemplar/pose_space.h"
#include "mvpose/exemplar/tree_builder.h"
#include "mvpose/sq/body.h"

namespace mvpose::testing {

inline constexpr std::uint32_t kNoParent = std::numeric_limits<std::uint32_t>::max();

// Per node, the node whose children include it (kNoParent for level 1), by
// a scan of every node's children (independent of the library's index).
inline std::vector<std::uint32_t> ParentsByScan(const exemplar::ExemplarTree& tree) {
  std::vector<std::uint32_t> parent(tree.nodes().size(), kNoParent);
  for (std::uint32_t i = 0; i < tree.nodes().size(); ++i) {
    const exemplar::TreeNode& n = tree.nodes()[i];
    for (std::uint32_t c = 0; c < n.num_children; ++c) parent[n.first_child + c] = i;
  }
  return parent;
}

inline exemplar::Density MakeDensity(exemplar::DensityFamily family, double mu, double sigma) {
  exemplar::Density d;
  d.family = family;
  d.mu = mu;
  d.sigma = sigma;
  return d;
}

// ------------------------------------------------------------ tiny tree

struct TinyTree {
  sq::BodyShape shape = sq::BodyShape::Generic();
  exemplar::TreeBuildOptions options;
  std::unique_ptr<exemplar::ExemplarTree> tree;
  std::unique_ptr<exemplar::PoseSpace> space;
  std::unique_ptr<exemplar::ExemplarRenderer> renderer;
  std::vector<std::uint32_t> parent;  // per node, kNoParent for level 1
};

// Builds the tiny preset's tree with its pose space and renderer; leaves
// `parent` to the caller.
inline void BuildTinyTree(TinyTree* t) {
  t->options = exemplar::TreeBuildOptions::Preset("tiny");
  const auto t0 = std::chrono::steady_clock::now();
  t->tree = std::make_unique<exemplar::ExemplarTree>(
      exemplar::ExemplarTree::FromData(exemplar::BuildTree(t->shape, t->options)));
  std::cout << "[ tiny     ] built in "
            << std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() << " s" << std::endl;
  t->space = std::make_unique<exemplar::PoseSpace>(t->options.pose_space, t->shape);
  t->renderer = std::make_unique<exemplar::ExemplarRenderer>(t->shape, t->options.view);
}

// The tiny tree, once per test binary (building it is the expensive part).
inline const TinyTree& Tiny() {
  static const TinyTree* tiny = [] {
    auto* t = new TinyTree;
    BuildTinyTree(t);
    t->parent = ParentsByScan(*t->tree);
    return t;
  }();
  return *tiny;
}

// ------------------------------------------------------------ synthetic frames

// A person (a rendered exemplar silhouette) pasted into a cluttered,
// noisy grey image that covers `roi` (image coordinates); the foreground is
// the pasted silhouette; `truth` is the image pixel of the exemplar origin.
struct SyntheticFrame {
  cv::Rect roi;
  cv::Mat1b image, foreground;
  cv::Point truth;
};

inline SyntheticFrame MakeFrame(const exemplar::ExemplarRenderer& renderer, const sq::UpperBodyPose& pose,
                                const cv::Point& roi_tl, const cv::Point& shift, std::mt19937* rng,
                                int distractors = 4, double noise = 3.0) {
  cv::Point origin;
  const cv::Mat1b sil = renderer.Silhouette(pose, &origin);
  const int margin = 24;
  SyntheticFrame f;
  f.roi = cv::Rect(roi_tl.x, roi_tl.y, sil.cols + 2 * margin, sil.rows + 2 * margin);
  f.image = cv::Mat1b(f.roi.size(), 90);
  f.foreground = cv::Mat1b::zeros(f.roi.size());
  std::uniform_int_distribution<int> grey(20, 235), px(0, f.roi.width - 1), py(0, f.roi.height - 1),
      side(6, 40);
  // Background clutter.
  for (int k = 0; k < distractors; ++k) {
    const cv::Point a(px(*rng), py(*rng));
    cv::rectangle(f.image, cv::Rect(a, cv::Size(side(*rng), side(*rng))), cv::Scalar(grey(*rng)), cv::FILLED);
  }
  // The person, with its origin at the frame centre + shift.
  const cv::Point at(margin + shift.x, margin + shift.y);  // where sil(0, 0) goes (roi-relative)
  for (int y = 0; y < sil.rows; ++y)
    for (int x = 0; x < sil.cols; ++x)
      if (sil(y, x)) {
        f.image(at.y + y, at.x + x) = 175;
        f.foreground(at.y + y, at.x + x) = 255;
      }
  f.truth = roi_tl + at + origin;
  // Clothing texture: small rectangles inside the person (internal edges).
  std::vector<cv::Point> inside;
  cv::findNonZero(f.foreground, inside);
  std::uniform_int_distribution<std::size_t> pick(0, inside.size() - 1);
  std::uniform_int_distribution<int> small(3, 8);
  for (int k = 0; k < distractors / 2; ++k) {
    const cv::Rect r(inside[pick(*rng)], cv::Size(small(*rng), small(*rng)));
    cv::Mat1b patch = f.image(r & cv::Rect(cv::Point(0, 0), f.roi.size()));
    cv::Mat1b mask = f.foreground(r & cv::Rect(cv::Point(0, 0), f.roi.size()));
    patch.setTo(cv::Scalar(120), mask);
  }
  std::normal_distribution<double> n(0.0, noise);
  for (int y = 0; y < f.image.rows; ++y)
    for (int x = 0; x < f.image.cols; ++x)
      f.image(y, x) = cv::saturate_cast<std::uint8_t>(f.image(y, x) + n(*rng));
  return f;
}

}  // namespace mvpose::testing
