// Background model per view: OpenCV's BackgroundSubtractorMOG2 (Zivkovic
// 2004), method/mvpose.md §1 step 1, with a bootstrap for sequences whose
// subject is present from the first frame.
#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include <opencv2/imgproc.hpp>
#include <opencv2/video/background_segm.hpp>
#include <tbb/parallel_for.h>

#include "mvpose/preprocess.h"

namespace mvpose {

bool BackgroundOptions::IsValid(std::string* why) const {
  auto fail = [&](const std::string& m) {
    if (why) *why = "background options: " + m;
    return false;
  };
  if (history < 1) return fail("history = " + std::to_string(history) + ": expected >= 1");
  if (!(var_threshold > 0)) return fail("var_threshold must be > 0");
  if (!(shadow_threshold > 0 && shadow_threshold < 1))
    return fail("shadow_threshold must lie in (0, 1)");
  if (!(learning_rate <= 1) || std::isnan(learning_rate))
    return fail("learning_rate must be < 0 (automatic) or in [0, 1]");
  if (bootstrap != BackgroundBootstrap::kNone && bootstrap_frames < 1)
    return fail("bootstrap_frames = " + std::to_string(bootstrap_frames) + ": expected >= 1");
  if (!(bootstrap_outlier_threshold > 0)) return fail("bootstrap_outlier_threshold must be > 0");
  if (protect_period < 0) return fail("protect_period must be >= 0");
  if (protect_dilation_px < 0) return fail("protect_dilation_px must be >= 0");
  if (!(closing_fraction >= 0 && closing_fraction <= 0.2))
    return fail("closing_fraction = " + std::to_string(closing_fraction) + ": expected 0..0.2");
  if (median_filter > 1 && median_filter % 2 == 0)
    return fail("median_filter = " + std::to_string(median_filter) + ": expected 0, 1 or an odd size");
  return true;
}

struct BackgroundModel::Impl {
  cv::Ptr<cv::BackgroundSubtractorMOG2> mog;
};

namespace {

cv::Ptr<cv::BackgroundSubtractorMOG2> MakeMog(const BackgroundOptions& o) {
  cv::Ptr<cv::BackgroundSubtractorMOG2> mog =
      cv::createBackgroundSubtractorMOG2(o.history, o.var_threshold, /*detectShadows=*/true);
  mog->setShadowThreshold(o.shadow_threshold);
  mog->setShadowValue(127);
  return mog;
}

// Per-pixel, per-channel median of equally sized 8-bit images.
cv::Mat TemporalMedian(const std::vector<cv::Mat>& images) {
  const int k = static_cast<int>(images.size());
  cv::Mat out(images[0].size(), images[0].type());
  const int row_len = images[0].cols * images[0].channels();
  tbb::parallel_for(0, out.rows, [&](int y) {
    std::vector<std::uint8_t> buf(k);
    std::uint8_t* dst = out.ptr<std::uint8_t>(y);
    for (int i = 0; i < row_len; ++i) {
      for (int j = 0; j < k; ++j) buf[j] = images[j].ptr<std::uint8_t>(y)[i];
      std::nth_element(buf.begin(), buf.begin() + k / 2, buf.end());
      dst[i] = buf[k / 2];
    }
  });
  return out;
}

// `image` with every pixel whose summed absolute channel difference to
// `median` exceeds `threshold` replaced by the median.
cv::Mat CleanWithMedian(const cv::Mat& image, const cv::Mat& median, double threshold) {
  cv::Mat diff;
  cv::absdiff(image, median, diff);
  cv::Mat dist;
  if (diff.channels() > 1) {
    cv::Mat flat = diff.reshape(1, diff.rows * diff.cols);
    cv::reduce(flat, dist, 1, cv::REDUCE_SUM, CV_32S);
    dist = dist.reshape(1, diff.rows);
  } else {
    diff.convertTo(dist, CV_32S);
  }
  cv::Mat outlier = dist > threshold;
  cv::Mat cleaned = image.clone();
  median.copyTo(cleaned, outlier);
  return cleaned;
}

}  // namespace

BackgroundModel::BackgroundModel(int num_views, const BackgroundOptions& options) : options_(options) {
  if (num_views < 1)
    throw std::invalid_argument("BackgroundModel: num_views = " + std::to_string(num_views) +
                                ": expected >= 1");
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("BackgroundModel: " + why);
  for (int v = 0; v < num_views; ++v) {
    models_.push_back(std::make_unique<Impl>());
    models_.back()->mog = MakeMog(options_);
  }
}

BackgroundModel::~BackgroundModel() = default;
BackgroundModel::BackgroundModel(BackgroundModel&&) noexcept = default;
BackgroundModel& BackgroundModel::operator=(BackgroundModel&&) noexcept = default;

void BackgroundModel::Bootstrap(const FrameImageLoader& load, int first_frame, int num_frames) {
  for (auto& m : models_) m->mog = MakeMog(options_);
  background_.clear();
  running_.clear();
  updates_ = 0;
  if (options_.bootstrap == BackgroundBootstrap::kNone || num_frames <= 0) return;
  if (!load) throw std::invalid_argument("BackgroundModel::Bootstrap: no frame loader");
  const int k = std::min(options_.bootstrap_frames, num_frames);
  // Frames spread evenly over the sequence (the centres of k equal bins).
  std::vector<std::vector<cv::Mat>> samples(num_views());
  for (int i = 0; i < k; ++i) {
    const int f = first_frame + static_cast<int>((i + 0.5) * num_frames / k);
    std::vector<cv::Mat> images = load(f);
    if (static_cast<int>(images.size()) != num_views())
      throw std::invalid_argument("BackgroundModel::Bootstrap: frame " + std::to_string(f) + " has " +
                                  std::to_string(images.size()) + " images, expected " +
                                  std::to_string(num_views()));
    for (int v = 0; v < num_views(); ++v) {
      const cv::Mat& im = images[v];
      if (im.empty() || im.depth() != CV_8U || (im.channels() != 1 && im.channels() != 3))
        throw std::invalid_argument("BackgroundModel::Bootstrap: frame " + std::to_string(f) +
                                    ", view " + std::to_string(v) +
                                    ": expected a non-empty 8-bit grey or BGR image");
      if (!samples[v].empty() &&
          (im.size() != samples[v][0].size() || im.type() != samples[v][0].type()))
        throw std::invalid_argument("BackgroundModel::Bootstrap: frame " + std::to_string(f) +
                                    ", view " + std::to_string(v) +
                                    ": size or type differs from the other frames");
      samples[v].push_back(im);
    }
  }
  const bool cleaned = options_.bootstrap == BackgroundBootstrap::kMedianCleaned;
  if (cleaned) {
    background_.resize(num_views());
    running_.resize(num_views());
  }
  tbb::parallel_for(0, num_views(), [&](int v) {
    cv::Mat median;
    if (cleaned) {
      median = TemporalMedian(samples[v]);
      background_[v] = median;
      median.convertTo(running_[v], CV_32F);
    }
    cv::Mat fg;
    for (const cv::Mat& im : samples[v]) {
      const cv::Mat input =
          cleaned ? CleanWithMedian(im, median, options_.bootstrap_outlier_threshold) : im;
      models_[v]->mog->apply(input, fg, -1.0);
    }
  });
}

void BackgroundModel::BootstrapFromPlates(const FrameImageLoader& load_plate, int count) {
  if (count < 1)
    throw std::invalid_argument("BackgroundModel::BootstrapFromPlates: count = " + std::to_string(count) +
                                ": expected >= 1 background plate");
  if (!load_plate) throw std::invalid_argument("BackgroundModel::BootstrapFromPlates: no plate loader");
  for (auto& m : models_) m->mog = MakeMog(options_);
  background_.clear();
  running_.clear();
  updates_ = 0;
  const int k = std::min(count, std::max(options_.bootstrap_frames, 1));
  std::vector<std::vector<cv::Mat>> plates(num_views());
  for (int i = 0; i < k; ++i) {
    // All plates if there are few, else k spread evenly.
    const int p = k == count ? i : static_cast<int>((i + 0.5) * count / k);
    std::vector<cv::Mat> images = load_plate(p);
    if (static_cast<int>(images.size()) != num_views())
      throw std::invalid_argument("BackgroundModel::BootstrapFromPlates: plate " + std::to_string(p) + " has " +
                                  std::to_string(images.size()) + " images, expected " +
                                  std::to_string(num_views()));
    for (int v = 0; v < num_views(); ++v) {
      const cv::Mat& im = images[v];
      if (im.empty() || im.depth() != CV_8U || (im.channels() != 1 && im.channels() != 3))
        throw std::invalid_argument("BackgroundModel::BootstrapFromPlates: plate " + std::to_string(p) +
                                    ", view " + std::to_string(v) +
                                    ": expected a non-empty 8-bit grey or BGR image");
      if (!plates[v].empty() && (im.size() != plates[v][0].size() || im.type() != plates[v][0].type()))
        throw std::invalid_argument("BackgroundModel::BootstrapFromPlates: plate " + std::to_string(p) +
                                    ", view " + std::to_string(v) +
                                    ": size or type differs from the other plates");
      plates[v].push_back(im);
    }
  }
  const bool cleaned = options_.bootstrap == BackgroundBootstrap::kMedianCleaned;
  const int samples = std::max(k, options_.bootstrap_frames);
  background_.resize(num_views());
  running_.resize(num_views());
  tbb::parallel_for(0, num_views(), [&](int v) {
    const cv::Mat median = TemporalMedian(plates[v]);
    background_[v] = median;
    median.convertTo(running_[v], CV_32F);
    if (cleaned) {
      for (cv::Mat& im : plates[v]) im = CleanWithMedian(im, median, options_.bootstrap_outlier_threshold);
    }
    cv::Mat fg;
    for (int i = 0; i < samples; ++i) models_[v]->mog->apply(plates[v][i % k], fg, -1.0);
  });
}

void BackgroundModel::CheckImages(const std::vector<cv::Mat>& images, const char* what) const {
  if (static_cast<int>(images.size()) != num_views())
    throw std::invalid_argument(std::string("BackgroundModel::") + what + ": " + std::to_string(images.size()) +
                                " images, expected one per view (" + std::to_string(num_views()) + ")");
  for (int v = 0; v < num_views(); ++v) {
    const cv::Mat& im = images[v];
    if (im.empty() || im.depth() != CV_8U || (im.channels() != 1 && im.channels() != 3))
      throw std::invalid_argument(std::string("BackgroundModel::") + what + ": view " + std::to_string(v) +
                                  ": expected a non-empty 8-bit grey or BGR image");
  }
}

cv::Mat BackgroundModel::Postprocess(const cv::Mat& raw) const {
  // 255 = foreground, 127 = shadow (treated as background), 0 = background.
  cv::Mat fg = raw > 200;
  if (options_.median_filter > 1) cv::medianBlur(fg, fg, options_.median_filter);
  const int d = 2 * static_cast<int>(std::lround(0.5 * (options_.closing_fraction * fg.rows - 1))) + 1;
  if (options_.closing_fraction > 0 && d >= 3) {
    cv::morphologyEx(fg, fg, cv::MORPH_CLOSE, cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(d, d)));
  }
  return fg;
}

std::vector<cv::Mat> BackgroundModel::Apply(const std::vector<cv::Mat>& images) {
  CheckImages(images, "Apply");
  std::vector<cv::Mat> masks(images.size());
  tbb::parallel_for(0, num_views(), [&](int v) {
    cv::Mat raw;
    models_[v]->mog->apply(images[v], raw, options_.learning_rate);
    masks[v] = Postprocess(raw);
  });
  return masks;
}

std::vector<cv::Mat> BackgroundModel::Classify(const std::vector<cv::Mat>& images) const {
  CheckImages(images, "Classify");
  std::vector<cv::Mat> masks(images.size());
  tbb::parallel_for(0, num_views(), [&](int v) {
    cv::Mat raw;
    models_[v]->mog->apply(images[v], raw, 0.0);
    masks[v] = Postprocess(raw);
  });
  return masks;
}

void BackgroundModel::Update(const std::vector<cv::Mat>& images, const std::vector<cv::Mat>& protect) {
  CheckImages(images, "Update");
  if (!protect.empty() && protect.size() != images.size())
    throw std::invalid_argument("BackgroundModel::Update: expected one protection mask per view or none");
  if (running_.size() != images.size()) {
    running_.assign(images.size(), cv::Mat());
    for (int v = 0; v < num_views(); ++v) images[v].convertTo(running_[v], CV_32F);
  }
  ++updates_;
  const bool unprotected = options_.protect_period == 0 || updates_ % options_.protect_period == 0;
  const double rate = options_.learning_rate >= 0 ? options_.learning_rate : 1.0 / options_.history;
  tbb::parallel_for(0, num_views(), [&](int v) {
    const cv::Mat& im = images[v];
    if (running_[v].size() != im.size() || running_[v].channels() != im.channels())
      throw std::invalid_argument("BackgroundModel::Update: view " + std::to_string(v) +
                                  ": size or type differs from the earlier frames");
    cv::Mat guard;
    if (!protect.empty() && !protect[v].empty()) {
      if (protect[v].type() != CV_8UC1 || protect[v].size() != im.size())
        throw std::invalid_argument("BackgroundModel::Update: protection mask " + std::to_string(v) +
                                    " must be 8UC1 of the image's size");
      guard = protect[v];
      if (options_.protect_dilation_px > 0) {
        const int k = 2 * options_.protect_dilation_px + 1;
        cv::dilate(guard, guard, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(k, k)));
      }
    }
    cv::Mat input = im;
    if (!guard.empty() && !unprotected) {
      input = im.clone();
      cv::Mat bg;
      running_[v].convertTo(bg, CV_8U);
      bg.copyTo(input, guard);
    }
    cv::Mat raw;
    models_[v]->mog->apply(input, raw, options_.learning_rate);
    // The running estimate follows the lighting outside the people.
    if (guard.empty())
      cv::accumulateWeighted(im, running_[v], rate);
    else
      cv::accumulateWeighted(im, running_[v], rate, ~guard);
  });
}

}  // namespace mvpose
