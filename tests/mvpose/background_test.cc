// Background model (mvpose/preprocess.h): MOG2 per view, shadows as
// background, bootstrap for a subject present from the first frame.
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "mvpose/preprocess.h"
#include "test_utils.h"

namespace mvpose {
namespace {

constexpr int kW = 320, kH = 240, kFrames = 30;

// A textured static background with sensor noise, a uniformly coloured
// "subject" rectangle crossing the image from frame 0 on, and a shadow
// (the background darkened to 60 %) following it.
class Sequence {
 public:
  explicit Sequence(std::uint32_t seed) {
    cv::Mat tex(kH, kW, CV_32FC3);
    cv::theRNG().state = seed;
    cv::randu(tex, 0, 1);
    cv::GaussianBlur(tex, tex, cv::Size(0, 0), 3.0);
    cv::normalize(tex, tex, 60, 200, cv::NORM_MINMAX);
    tex.convertTo(background_, CV_8UC3);
  }
  static cv::Rect Subject(int f) { return cv::Rect(10 + 9 * f, 60, 40, 100); }
  static cv::Rect Shadow(int f) { return cv::Rect(10 + 9 * f + 40, 130, 30, 30); }

  cv::Mat Frame(int f) { return Render(Subject(f), Shadow(f)); }
  // The subject at `subject` (empty = none) and its shadow at `shadow`.
  cv::Mat Render(const cv::Rect& subject, const cv::Rect& shadow_rect,
                 const cv::Scalar& colour = cv::Scalar(40, 190, 90)) {
    cv::Mat im;
    background_.convertTo(im, CV_32FC3);
    cv::Mat shadow = im(shadow_rect & cv::Rect(0, 0, kW, kH));
    shadow *= 0.6;
    im(subject & cv::Rect(0, 0, kW, kH)).setTo(colour);
    cv::Mat noise(kH, kW, CV_32FC3);
    cv::randn(noise, 0, 3.0);
    im += noise;
    cv::Mat out;
    im.convertTo(out, CV_8UC3);
    return out;
  }
  std::vector<cv::Mat> Frames(int f) { return {Frame(f), Frame(f)}; }  // two "views"

 private:
  cv::Mat background_;
};

double IoU(const cv::Mat& a, const cv::Mat& b) {
  const double u = cv::countNonZero(a | b);
  return u > 0 ? cv::countNonZero(a & b) / u : 1.0;
}

cv::Mat RectMask(const cv::Rect& r) {
  cv::Mat m = cv::Mat::zeros(kH, kW, CV_8UC1);
  m(r & cv::Rect(0, 0, kW, kH)).setTo(255);
  return m;
}

struct Scores {
  double min_iou = 1, first_iou = 0, max_shadow = 0;
};

Scores RunSequence(BackgroundBootstrap bootstrap, std::uint32_t seed) {
  Sequence seq(seed);
  BackgroundOptions o;
  o.bootstrap = bootstrap;
  BackgroundModel model(2, o);
  model.Bootstrap([&](int f) { return seq.Frames(f); }, 0, kFrames);
  Scores s;
  for (int f = 0; f < kFrames; ++f) {
    const std::vector<cv::Mat> masks = model.Apply(seq.Frames(f));
    EXPECT_EQ(masks.size(), 2u);
    const double iou = IoU(masks[0], RectMask(Sequence::Subject(f)));
    if (f == 0) s.first_iou = iou;
    s.min_iou = std::min(s.min_iou, iou);
    const cv::Mat shadow = RectMask(Sequence::Shadow(f)) & ~RectMask(Sequence::Subject(f));
    s.max_shadow = std::max(s.max_shadow, cv::countNonZero(masks[0] & shadow) /
                                              std::max(1.0, static_cast<double>(cv::countNonZero(shadow))));
  }
  return s;
}

TEST(Background, MedianBootstrapFindsSubjectFromFrameZeroAndIgnoresShadows) {
  const Scores s = RunSequence(BackgroundBootstrap::kMedianCleaned, testing::TestSeed());
  // The subject covers each pixel in at most 5 of 30 frames, so the median
  // is the empty background: from frame 0 on the mask is the rectangle up
  // to the median filter's rounding of its corners. Later the online
  // update (rate 1/min(2 n, history)) starts to absorb this unnaturally
  // uniform subject where it rests for 4-5 frames (IoU dips to ~0.94).
  EXPECT_GT(s.first_iou, 0.98);
  EXPECT_GT(s.min_iou, 0.9);
  // A 40 % darkening is within the shadow factor (tau = 0.5).
  EXPECT_LT(s.max_shadow, 0.05);
}

TEST(Background, PlainLearningPassLearnsAFrequentSubjectAsBackground) {
  // Why the median cleaning: MOG2 counts every mode among the heaviest
  // ones summing to 1 - cf = 90 % of the weight as background, so a
  // subject covering a pixel in more than ~10 % of the learning frames
  // (here 15-20 %) becomes background there.
  const Scores s = RunSequence(BackgroundBootstrap::kLearningPass, testing::TestSeed());
  EXPECT_LT(s.first_iou, 0.5);
  EXPECT_LT(s.min_iou, 0.5);
}

TEST(Background, WithoutBootstrapTheFirstFrameIsLearntAsBackground) {
  // The comparison the bootstrap is for: a model started on frame 0
  // reports (almost) nothing in frame 0.
  const Scores s = RunSequence(BackgroundBootstrap::kNone, testing::TestSeed());
  EXPECT_LT(s.first_iou, 0.1);
}

TEST(Background, BootstrapBackgroundIsTheEmptyScene) {
  Sequence seq(testing::TestSeed());
  BackgroundModel model(2);
  model.Bootstrap([&](int f) { return seq.Frames(f); }, 0, kFrames);
  ASSERT_EQ(model.bootstrap_background().size(), 2u);
  // Median of noisy samples of the clean background: within ~1 grey level
  // (noise sigma 3, 25 samples: sigma of the median ~ 0.75) everywhere.
  cv::Mat clean = Sequence(testing::TestSeed()).Frame(1000);  // subject out of the image
  cv::Mat diff;
  cv::absdiff(model.bootstrap_background()[0], clean, diff);
  // `clean` carries its own noise (sigma 3): compare means, not pixels.
  EXPECT_LT(cv::mean(diff)[0], 3.5);
  EXPECT_LT(cv::mean(diff(Sequence::Subject(3)))[0], 4.0);
}

// A subject that barely moves (1 px every 10 frames) for the whole
// sequence, and plates of the empty scene (fresh noise each).
cv::Rect StillSubject(int f) { return cv::Rect(120 + f / 10, 60, 40, 100); }
std::vector<cv::Mat> StillFrames(Sequence& seq, int f) {
  const cv::Rect shadow(120 + f / 10 + 40, 130, 30, 30);
  return {seq.Render(StillSubject(f), shadow), seq.Render(StillSubject(f), shadow)};
}
std::vector<cv::Mat> Plate(Sequence& seq) { return {seq.Render({}, {}), seq.Render({}, {})}; }

TEST(Background, PlatesHoldASubjectThatStandsStillWhereTheSequenceBootstrapCannot) {
  Sequence seq(testing::TestSeed());
  // The sequence's median is the subject wherever it stands: absorbed.
  BackgroundModel from_sequence(2);
  from_sequence.Bootstrap([&](int f) { return StillFrames(seq, f); }, 0, kFrames);
  const double iou_sequence = IoU(from_sequence.Classify(StillFrames(seq, 0))[0], RectMask(StillSubject(0)));
  EXPECT_LT(iou_sequence, 0.1);
  // Plates: the subject is foreground from frame 0 on. Apply() learns at
  // 1/min(2 n, history) with n = bootstrap_frames = 25 samples (the 5
  // plates fed cyclically), so this unnaturally uniform subject keeps
  // IoU > 0.95 for its first frames.
  std::vector<std::vector<cv::Mat>> plates;
  for (int k = 0; k < 5; ++k) plates.push_back(Plate(seq));
  int calls = 0;
  BackgroundModel from_plates(2);
  from_plates.BootstrapFromPlates(
      [&](int k) {
        ++calls;
        return plates.at(k);
      },
      5);
  EXPECT_EQ(calls, 5);
  for (int f = 0; f < 4; ++f) {
    const double iou = IoU(from_plates.Apply(StillFrames(seq, f))[0], RectMask(StillSubject(f)));
    EXPECT_GT(iou, 0.95) << "frame " << f;
  }
  // Why the plates are fed cyclically: learning only the 5 plates once
  // leaves the rate at 1/min(2 n, history) = 1/12, and Apply() absorbs the
  // subject after one frame.
  BackgroundOptions once;
  once.bootstrap_frames = 5;
  BackgroundModel few_samples(2, once);
  few_samples.BootstrapFromPlates([&](int k) { return plates.at(k); }, 5);
  few_samples.Apply(StillFrames(seq, 0));
  EXPECT_LT(IoU(few_samples.Apply(StillFrames(seq, 1))[0], RectMask(StillSubject(1))), 0.1);
  // The background estimate is the plates' median: the empty scene.
  ASSERT_EQ(from_plates.bootstrap_background().size(), 2u);
  cv::Mat diff;
  cv::absdiff(from_plates.bootstrap_background()[1], seq.Render({}, {}), diff);
  EXPECT_LT(cv::mean(diff(StillSubject(0)))[0], 4.0);
}

TEST(Background, PlateOutliersAreCleanedByTheMedian) {
  // A passer-by in one of 5 plates: fed cyclically it is 20 % of the
  // learnt samples, above MOG2's 10 % (1 - background ratio), so without
  // the median cleaning it becomes a background mode.
  Sequence seq(testing::TestSeed());
  const cv::Rect passer(200, 40, 30, 80);
  const cv::Scalar colour(200, 60, 160);
  std::vector<std::vector<cv::Mat>> plates;
  for (int k = 0; k < 5; ++k)
    plates.push_back(k == 2 ? std::vector<cv::Mat>{seq.Render(passer, {}, colour), seq.Render(passer, {}, colour)}
                            : Plate(seq));
  const std::vector<cv::Mat> frame = {seq.Render(passer, {}, colour), seq.Render(passer, {}, colour)};
  auto found = [&](BackgroundBootstrap b) {
    BackgroundOptions o;
    o.bootstrap = b;
    BackgroundModel model(2, o);
    model.BootstrapFromPlates([&](int k) { return plates.at(k); }, 5);
    return IoU(model.Classify(frame)[0], RectMask(passer));
  };
  EXPECT_GT(found(BackgroundBootstrap::kMedianCleaned), 0.95);
  EXPECT_LT(found(BackgroundBootstrap::kLearningPass), 0.1);
}

TEST(Background, ClosingFillsHolesThatBackgroundColouredClothesLeave) {
  // The subject's rectangle shows the background through a grid of 4 x 4
  // pixel holes every 8 pixels (clothes the colour of what is behind).
  Sequence seq(testing::TestSeed());
  std::vector<std::vector<cv::Mat>> plates;
  for (int k = 0; k < 5; ++k) plates.push_back(Plate(seq));
  const cv::Rect subject(100, 50, 60, 120);
  const cv::Mat plain = seq.Render({}, {});
  cv::Mat holed = seq.Render(subject, {});
  for (int y = subject.y + 4; y + 4 <= subject.br().y - 4; y += 8)
    for (int x = subject.x + 4; x + 4 <= subject.br().x - 4; x += 8)
      plain(cv::Rect(x, y, 4, 4)).copyTo(holed(cv::Rect(x, y, 4, 4)));
  const std::vector<cv::Mat> frame = {holed, holed};
  auto mask = [&](double fraction) {
    BackgroundOptions o;
    o.closing_fraction = fraction;
    BackgroundModel model(2, o);
    model.BootstrapFromPlates([&](int k) { return plates.at(k); }, 5);
    return model.Classify(frame)[0];
  };
  const cv::Mat inner = RectMask(cv::Rect(subject.x + 4, subject.y + 4, subject.width - 8, subject.height - 8));
  const auto filled = [&](const cv::Mat& m) {
    return cv::countNonZero(m & inner) / static_cast<double>(cv::countNonZero(inner));
  };
  const cv::Mat open = mask(0), closed = mask(0.03);  // 0.03 x 240 rows: a 7-pixel kernel
  EXPECT_LT(filled(open), 0.9);
  EXPECT_GT(filled(closed), 0.99);
  // The outline stays where it was.
  EXPECT_GT(IoU(closed, RectMask(subject)), 0.95);
  BackgroundOptions bad;
  bad.closing_fraction = -0.1;
  EXPECT_FALSE(bad.IsValid());
}

TEST(Background, PlateBootstrapRejectsBadInput) {
  BackgroundModel model(2);
  const auto ok = [](int) { return std::vector<cv::Mat>(2, cv::Mat(kH, kW, CV_8UC3, cv::Scalar::all(90))); };
  EXPECT_THROW(model.BootstrapFromPlates(ok, 0), std::invalid_argument);
  EXPECT_THROW(model.BootstrapFromPlates(FrameImageLoader(), 3), std::invalid_argument);
  auto message = [&](const FrameImageLoader& load) {
    try {
      model.BootstrapFromPlates(load, 3);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no exception");
  };
  EXPECT_THAT(message([](int) { return std::vector<cv::Mat>(1, cv::Mat(kH, kW, CV_8UC3)); }),
              ::testing::HasSubstr("plate 0 has 1 images, expected 2"));
  EXPECT_THAT(message([](int k) {
                return std::vector<cv::Mat>(2, cv::Mat(k == 1 ? kH / 2 : kH, kW, CV_8UC3, cv::Scalar::all(90)));
              }),
              ::testing::HasSubstr("plate 1, view 0: size or type differs"));
  EXPECT_THAT(message([](int) { return std::vector<cv::Mat>(2, cv::Mat()); }),
              ::testing::HasSubstr("plate 0, view 0: expected a non-empty 8-bit"));
}

TEST(Background, RejectsBadInput) {
  EXPECT_THROW(BackgroundModel(0), std::invalid_argument);
  BackgroundOptions o;
  o.median_filter = 4;
  EXPECT_THROW(BackgroundModel(2, o), std::invalid_argument);
  BackgroundModel model(2);
  EXPECT_THROW(model.Apply({cv::Mat(kH, kW, CV_8UC3)}), std::invalid_argument);
  EXPECT_THROW(model.Apply({cv::Mat(kH, kW, CV_8UC3), cv::Mat()}), std::invalid_argument);
  EXPECT_THROW(model.Bootstrap([](int) { return std::vector<cv::Mat>(1, cv::Mat(kH, kW, CV_8UC3)); }, 0, 10),
               std::invalid_argument);
}

}  // namespace
}  // namespace mvpose
