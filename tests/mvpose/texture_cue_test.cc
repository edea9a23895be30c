#include "mvpose/texture_cue.h"

#include <chrono>
#include <cmath>
#include <ctime>
#include <iostream>
#include <memory>
#include <numbers>
#include <random>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "mvpose/dataset.h"
#include "mvpose/exemplar/matcher.h"
#include "mvpose/pipeline.h"
#include "mvpose/preprocess.h"
#include "mvpose/sq/camera.h"
#include "mvpose/sq/kinematics.h"
#include "mvpose/sq/raycaster.h"
#include "mvpose/synth.h"
#include "test_utils.h"

namespace mvpose {
namespace {

// A state and its twin turned front to back (the torso turned by 180 deg
// about the vertical); the chooser keeps the one whose front faces the motion.
TEST(TexturePoseFacingMotion, PicksTheStateFacingTheMotion) {
  const sq::BodyShape shape = sq::BodyShape::Generic();
  auto make = [&](double x, double turn) {
    Hypothesis h;
    h.pose = sq::UpperBodyPose::Canonical(Eigen::Vector3d(x, 0, 1.2));  // faces world +x
    h.pose[sq::pose_index::kTorsoPsi] += turn;  // psi_t: the heading (docs/body-model.md)
    FillLocations(shape, &h);
    return h;
  };
  const std::vector<Hypothesis> tracked = {make(0, std::numbers::pi), make(1.5, 0)};  // turned; far away
  const std::vector<Hypothesis> detected = {make(0.05, 0)};
  const Hypothesis& reference = tracked[0];
  const Eigen::Vector3d forwards(0.5, 0, 0);
  EXPECT_EQ(TexturePoseFacingMotion({&tracked, &detected}, reference, forwards, 60), &detected[0]);
  EXPECT_EQ(TexturePoseFacingMotion({&tracked, &detected}, reference, -forwards, 60), &tracked[0]);
  // Sideways motion: neither front is within 60 degrees of it, both within 90.
  const Eigen::Vector3d sideways(0, 0.5, 0);
  EXPECT_EQ(TexturePoseFacingMotion({&tracked, &detected}, reference, sideways, 60), nullptr);
  EXPECT_NE(TexturePoseFacingMotion({&tracked, &detected}, reference, sideways, 90.01), nullptr);
  // 45 degrees off the front.
  EXPECT_EQ(TexturePoseFacingMotion({&tracked, &detected}, reference, Eigen::Vector3d(0.3, 0.3, 0), 50),
            &detected[0]);
  EXPECT_EQ(TexturePoseFacingMotion({&tracked, &detected}, reference, Eigen::Vector3d(0.3, 0.3, 0), 40), nullptr);
  EXPECT_EQ(TexturePoseFacingMotion({}, reference, forwards, 60), nullptr);
}

TEST(TexturePoseFacingMotion, OptionsAreChecked) {
  TextureCueOptions o;
  EXPECT_TRUE(o.IsValid());
  o.orientation_frames = 0;
  EXPECT_FALSE(o.IsValid());
  o = TextureCueOptions();
  o.orientation_max_angle_deg = 0;
  EXPECT_FALSE(o.IsValid());
  o = TextureCueOptions();
  o.orientation_speed = -0.01;
  EXPECT_FALSE(o.IsValid());
}

namespace pi = sq::pose_index;
constexpr double kDeg = std::numbers::pi / 180;
constexpr double kScale = 0.6;  // the views' image scale (p_s = scale * p)

// Colour per part, the torso's front (primitive x > 0) and back differing.
cv::Vec3b PaintBgr(int part, const Eigen::Vector3d& local) {
  switch (static_cast<sq::Part>(part)) {
    case sq::Part::kTorso:
      return local.x() > 0 ? cv::Vec3b(40, 40, 200) : cv::Vec3b(40, 200, 220);
    case sq::Part::kLeftUpperArm:
    case sq::Part::kLeftLowerArm:
      return {60, 180, 60};
    case sq::Part::kRightUpperArm:
    case sq::Part::kRightLowerArm:
      return {210, 80, 40};
    default:
      return {120, 160, 220};
  }
}

// A person's frame: the body painted per part and ray cast in the scaled
// reference cameras, as PersonViews with colour crops over their roi.
class PaintedFrames {
 public:
  PaintedFrames()
      : shape_(sq::BodyShape::Generic()), raycaster_(shape_), cameras_(sq::ReferenceRig()) {}

  PersonFrame Frame(int index, const sq::UpperBodyPose& pose, bool colour = true) const {
    const sq::PosedBody body = sq::PoseBody(shape_, pose);
    const auto scene = raycaster_.NewScene(body);
    PersonFrame f;
    f.frame = index;
    f.shape = &shape_;
    for (std::size_t c = 0; c < cameras_.size(); ++c) {
      const sq::Camera& cam = cameras_[c];
      Eigen::Matrix3d K = cam.K();
      K.row(0) *= kScale;
      K.row(1) *= kScale;
      const sq::Camera scaled(cam.name(), static_cast<int>(std::ceil(cam.width() * kScale)),
                              static_cast<int>(std::ceil(cam.height() * kScale)), K, cam.R(),
                              cam.center());
      const sq::View view = sq::View::Perspective(scaled);
      const sq::PixelRect roi = scene->BoundingRect(view).Expanded(15).Intersect(view.ImageRect());
      const auto buf = scene->Render(view, roi);
      cv::Mat3b img(roi.height, roi.width, cv::Vec3b(90, 90, 90));
      for (int y = roi.y; y < roi.y_end(); ++y)
        for (int x = roi.x; x < roi.x_end(); ++x) {
          const int part = buf.part.at(x, y);
          if (part < 0) continue;
          const Eigen::Vector3d local =
              body.world_from_primitive[part].inverse() * buf.point.at(x, y).cast<double>();
          img(y - roi.y, x - roi.x) = PaintBgr(part, local);
        }
      PersonView pv;
      pv.camera_index = static_cast<int>(c);
      pv.camera = &cam;
      pv.scale = kScale;
      pv.features.edges.roi = cv::Rect(roi.x, roi.y, roi.width, roi.height);
      if (colour) pv.colour = img;
      f.views.push_back(std::move(pv));
    }
    return f;
  }

  const sq::BodyShape& shape() const { return shape_; }

 private:
  sq::BodyShape shape_;
  sq::Raycaster raycaster_;
  std::vector<sq::Camera> cameras_;
};

// Symmetric arms, so that the torso turned by 180 degrees has nearly the
// same silhouette with the arms and the torso's sides exchanged.
sq::UpperBodyPose Truth(int frame) {
  sq::UpperBodyPose p =
      sq::UpperBodyPose::Canonical(sq::GetReferenceRigInfo().axes_meeting_point_world);
  p[pi::kTorsoPsi] = (30 + 3 * frame) * kDeg;
  p[pi::kX] += 0.01 * frame;
  return p;
}

sq::UpperBodyPose Turned(const sq::UpperBodyPose& p) {
  sq::UpperBodyPose q = p;
  q[pi::kTorsoPsi] += 180 * kDeg;
  return q;
}

Hypothesis Hyp(const sq::UpperBodyPose& pose) {
  Hypothesis h;
  h.pose = pose;
  return h;
}

// Hand-made classes: target scores near 1, non-target scores near 20
// (log-normals of equal spread, so that the log ratio falls monotonically).
exemplar::DensitySet HandClasses() {
  exemplar::DensitySet set;
  exemplar::Density target, nontarget;
  target.family = exemplar::DensityFamily::kLogNormal;
  target.mu = 0.0;
  target.sigma = 0.8;
  nontarget.family = exemplar::DensityFamily::kLogNormal;
  nontarget.mu = std::log(20.0);
  nontarget.sigma = 0.8;
  set.Set(TextureCue::kTargetDensity, target);
  set.Set(TextureCue::kNonTargetDensity, nontarget);
  set.provenance()[TextureCue::kPriorKey] = "0.2";
  return set;
}

class TextureCueTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() { frames_ = std::make_unique<PaintedFrames>(); }
  static void TearDownTestSuite() { frames_.reset(); }
  static std::unique_ptr<PaintedFrames> frames_;
};
std::unique_ptr<PaintedFrames> TextureCueTest::frames_;

TEST_F(TextureCueTest, ColourViewsMapScaledCrops) {
  const PersonFrame f = frames_->Frame(0, Truth(0));
  const std::vector<adapt::ColourView> views = ColourViewsOf(f);
  ASSERT_EQ(views.size(), 3u);
  for (std::size_t c = 0; c < views.size(); ++c) {
    EXPECT_EQ(views[c].scale, kScale);
    EXPECT_EQ(views[c].offset, f.views[c].features.edges.roi.tl());
    EXPECT_EQ(views[c].rgb.size(), f.views[c].colour.size());
  }
  PersonFrame bad = f;
  bad.views[1].colour = cv::Mat3b(3, 3, cv::Vec3b(1, 2, 3));
  EXPECT_THROW(ColourViewsOf(bad), std::invalid_argument);
  const PersonFrame grey = frames_->Frame(0, Truth(0), /*colour=*/false);
  EXPECT_TRUE(ColourViewsOf(grey).empty());
}

TEST_F(TextureCueTest, ContributesNothingBeforeTheDelayAndAFiniteTermAfter) {
  TextureCueOptions options;
  options.delay = 3;
  TextureCue cue(frames_->shape(), options);
  ASSERT_TRUE(cue.SetClasses(HandClasses()));
  const std::vector<exemplar::EdgePoint> no_outline;
  for (int f = 0; f < 3; ++f) {
    const PersonFrame frame = frames_->Frame(f, Truth(f));
    EXPECT_EQ(cue.LogTerm(frame, 0, Hyp(Truth(f)), no_outline), 0.0);
    EXPECT_EQ(cue.LogTerm(frame, 0, Hyp(Turned(Truth(f))), no_outline), 0.0);
    EXPECT_FALSE(cue.active());
    cue.Learn(frame, Truth(f));
    EXPECT_EQ(cue.frames_learned(), f + 1);
  }
  EXPECT_TRUE(cue.active());
  const PersonFrame frame = frames_->Frame(3, Truth(3));
  const double good = cue.LogTerm(frame, 0, Hyp(Truth(3)), no_outline);
  const double bad = cue.LogTerm(frame, 0, Hyp(Turned(Truth(3))), no_outline);
  const adapt::TextureMatch m_good = cue.Match(frame, Truth(3));
  const adapt::TextureMatch m_bad = cue.Match(frame, Turned(Truth(3)));
  std::cout << "scores " << m_good.score << " / " << m_bad.score << ", terms " << good << " / "
            << bad << "\n";
  EXPECT_TRUE(std::isfinite(good));
  EXPECT_TRUE(std::isfinite(bad));
  EXPECT_LE(good, 0.0);
  EXPECT_GT(good, bad + 10);
  // The term is rho * log p_T of the score (A5)/(A6), reported with view 0.
  EXPECT_NEAR(good, 12.5 * cue.LogPosterior(m_good.score), 1e-9);
  EXPECT_NEAR(bad, 12.5 * cue.LogPosterior(m_bad.score), 1e-9);
  EXPECT_EQ(cue.LogTerm(frame, 1, Hyp(Truth(3)), no_outline), 0.0);
  EXPECT_EQ(cue.LogTerm(frame, 2, Hyp(Turned(Truth(3))), no_outline), 0.0);
  // Without colour crops the cue abstains; Learn refuses.
  const PersonFrame grey = frames_->Frame(3, Truth(3), /*colour=*/false);
  EXPECT_EQ(cue.LogTerm(grey, 0, Hyp(Turned(Truth(3))), no_outline), 0.0);
  EXPECT_THROW(cue.Learn(grey, Truth(3)), std::invalid_argument);
  cue.Reset();
  EXPECT_EQ(cue.frames_learned(), 0);
  EXPECT_EQ(cue.LogTerm(frame, 0, Hyp(Turned(Truth(3))), no_outline), 0.0);
}

TEST_F(TextureCueTest, LearnedTexelsHoldThePaintedColours) {
  TextureCueOptions options;
  options.delay = 0;
  TextureCue cue(frames_->shape(), options);
  cue.Learn(frames_->Frame(0, Truth(0)), Truth(0));
  // Each texel's mean should be nearest to its own part's paint among all
  // paints and the background (the chromaticity (R, G, B) / (R + G + B) of
  // a uniform region; thin limbs at this scale mix with their surroundings,
  // so nearest rather than equal).
  const std::vector<cv::Vec3b> paints = {{90, 90, 90},  {40, 40, 200}, {40, 200, 220},
                                         {60, 180, 60}, {210, 80, 40}, {120, 160, 220}};
  auto chroma = [](const cv::Vec3b& c) {
    const double sum = c[0] + c[1] + c[2];
    return Eigen::Vector3d(c[2] / sum, c[1] / sum, c[0] / sum);
  };
  auto nearest = [&](const Eigen::Vector3d& x) {
    int best = 0;
    for (int k = 1; k < static_cast<int>(paints.size()); ++k)
      if ((x - chroma(paints[k])).norm() < (x - chroma(paints[best])).norm()) best = k;
    return best;
  };
  const struct {
    sq::Part part;
    int paint;
  } expected[] = {{sq::Part::kLeftUpperArm, 3},
                  {sq::Part::kLeftLowerArm, 3},
                  {sq::Part::kRightUpperArm, 4},
                  {sq::Part::kRightLowerArm, 4},
                  {sq::Part::kHead, 5}};
  for (const auto& e : expected) {
    const int begin = adapt::TexelBegin(e.part);
    int present = 0, right = 0;
    for (int t = begin; t < begin + adapt::NumTexels(e.part); ++t) {
      const adapt::Texel& texel = cue.model().texels()[t];
      if (texel.count == 0) continue;
      ++present;
      if (nearest(texel.mean) == e.paint) ++right;
    }
    std::cout << sq::Name(e.part) << ": " << right << " of " << present
              << " present texels nearest their paint\n";
    EXPECT_GT(present, 64);
    EXPECT_GT(right, present * 3 / 4);
  }
}

TEST_F(TextureCueTest, UntrainedCueAbstainsUnlessWeighted) {
  TextureCueOptions options;
  options.delay = 1;
  TextureCue abstaining(frames_->shape(), options);
  options.untrained_weight = 0.5;
  TextureCue weighted(frames_->shape(), options);
  const PersonFrame f0 = frames_->Frame(0, Truth(0));
  abstaining.Learn(f0, Truth(0));
  weighted.Learn(f0, Truth(0));
  const PersonFrame f1 = frames_->Frame(1, Truth(1));
  const std::vector<exemplar::EdgePoint> none;
  EXPECT_FALSE(abstaining.has_classes());
  EXPECT_EQ(abstaining.LogTerm(f1, 0, Hyp(Turned(Truth(1))), none), 0.0);
  const adapt::TextureMatch m = weighted.Match(f1, Turned(Truth(1)));
  ASSERT_GE(m.common, options.min_common_texels);
  EXPECT_NEAR(weighted.LogTerm(f1, 0, Hyp(Turned(Truth(1))), none), -0.5 * m.score, 1e-9);
  // A pose far outside every crop has no texel in common: no_overlap_score.
  sq::UpperBodyPose away = Truth(1);
  away[pi::kX] += 30;
  EXPECT_NEAR(weighted.LogTerm(f1, 0, Hyp(away), none), -0.5 * options.no_overlap_score, 1e-9);
  EXPECT_FALSE(weighted.SetClasses(exemplar::DensitySet()));
  EXPECT_FALSE(weighted.has_classes());
  EXPECT_THROW(abstaining.LogPosterior(1.0), std::logic_error);
}

TEST_F(TextureCueTest, TrainedClassesSeparateNearFromFarHypotheses) {
  std::vector<PersonFrame> store;
  store.reserve(6);
  std::vector<TextureTrainingFrame> sequence;
  std::mt19937 rng(testing::TestSeed());
  std::normal_distribution<double> noise(0.0, 1.0);
  for (int f = 0; f < 6; ++f) {
    store.push_back(frames_->Frame(f, Truth(f)));
    TextureTrainingFrame tf;
    tf.frame = &store.back();
    tf.truth = Truth(f);
    for (int k = 0; k < 12; ++k) {
      sq::UpperBodyPose near = Truth(f);  // a few cm off
      for (int i = 0; i < 3; ++i) near[i] += 0.01 * noise(rng);
      for (int i = 3; i < sq::kUpperBodyPoseDim; ++i) near[i] += 2 * kDeg * noise(rng);
      tf.hypotheses.push_back(near);
      sq::UpperBodyPose far = k % 2 ? Turned(Truth(f)) : Truth(f);
      for (int i = 3; i < sq::kUpperBodyPoseDim; ++i) far[i] += 30 * kDeg * noise(rng);
      tf.hypotheses.push_back(far);
    }
    sequence.push_back(std::move(tf));
  }
  TextureClassOptions options;
  exemplar::DensitySet set;
  const TextureClassReport rep = TrainTextureClasses(frames_->shape(), {sequence}, options, &set);
  std::cout << rep.ToString() << "\n";
  ASSERT_TRUE(rep.fitted);
  EXPECT_EQ(rep.frames_scored, 5);
  EXPECT_GE(rep.target, 10);
  EXPECT_GE(rep.nontarget, 10);
  EXPECT_LT(rep.mean_target_score, 0.5 * rep.mean_nontarget_score);
  ASSERT_NE(set.Find(TextureCue::kTargetDensity), nullptr);
  ASSERT_NE(set.Find(TextureCue::kNonTargetDensity), nullptr);
  ASSERT_EQ(set.provenance().count(TextureCue::kPriorKey), 1u);
  EXPECT_NEAR(std::atof(set.provenance().at(TextureCue::kPriorKey).c_str()), rep.prior_target,
              1e-9);
  EXPECT_GT(rep.near_hypotheses, 0);
  EXPECT_LT(rep.near_hypotheses, rep.hypotheses);

  // The learned classes rank the truth above the turned pose.
  TextureCueOptions cue_options;
  cue_options.delay = 2;
  TextureCue cue(frames_->shape(), cue_options);
  ASSERT_TRUE(cue.SetClasses(set));
  for (int f = 0; f < 2; ++f) cue.Learn(store[f], Truth(f));
  const std::vector<exemplar::EdgePoint> none;
  const double good = cue.LogTerm(store[2], 0, Hyp(Truth(2)), none);
  const double bad = cue.LogTerm(store[2], 0, Hyp(Turned(Truth(2))), none);
  std::cout << "learned classes: true " << good << ", turned " << bad << "\n";
  EXPECT_GT(good, bad);

  TextureTrainingFrame null_frame;
  EXPECT_THROW(TrainTextureClasses(frames_->shape(), {{null_frame}}, options, &set),
               std::invalid_argument);
  EXPECT_THROW(TrainTextureClasses(frames_->shape(), {sequence}, options, nullptr),
               std::invalid_argument);
}

TEST_F(TextureCueTest, OneModelPerPersonByFootPoint) {
  TextureCueOptions options;
  options.delay = 2;
  TextureCue cue(frames_->shape(), options);
  ASSERT_TRUE(cue.SetClasses(HandClasses()));
  // Person A at the origin learns the true pose; person B, 3 m away, learns
  // the turned pose on the same images (a different texture).
  auto at = [](PersonFrame f, double x) {
    f.foot_point = Eigen::Vector3d(x, 0, 0);
    return f;
  };
  for (int f = 0; f < 2; ++f) {
    cue.Learn(at(frames_->Frame(f, Truth(f)), 0.0), Truth(f));
    EXPECT_EQ(cue.frames_learned(), f + 1);
    cue.Learn(at(frames_->Frame(f, Truth(f)), 3.0), Turned(Truth(f)));
  }
  EXPECT_EQ(cue.num_people(), 2);
  const std::vector<exemplar::EdgePoint> none;
  const PersonFrame a = at(frames_->Frame(2, Truth(2)), 0.1);
  const PersonFrame b = at(frames_->Frame(2, Truth(2)), 3.1);
  EXPECT_EQ(cue.frames_learned(a), 2);
  EXPECT_TRUE(cue.active(b));
  EXPECT_GT(cue.LogTerm(a, 0, Hyp(Truth(2)), none),
            cue.LogTerm(a, 0, Hyp(Turned(Truth(2))), none) + 10);
  EXPECT_GT(cue.LogTerm(b, 0, Hyp(Turned(Truth(2))), none),
            cue.LogTerm(b, 0, Hyp(Truth(2)), none) + 10);
  // Nobody learned near x = 10 m: the cue abstains there.
  const PersonFrame c = at(frames_->Frame(2, Truth(2)), 10.0);
  EXPECT_EQ(cue.frames_learned(c), 0);
  EXPECT_EQ(cue.LogTerm(c, 0, Hyp(Turned(Truth(2))), none), 0.0);
  // A third person beyond max_people replaces the least recently updated.
  options.max_people = 2;
  TextureCue small(frames_->shape(), options);
  small.Learn(at(frames_->Frame(0, Truth(0)), 0.0), Truth(0));
  small.Learn(at(frames_->Frame(0, Truth(0)), 3.0), Truth(0));
  small.Learn(at(frames_->Frame(0, Truth(0)), 6.0), Truth(0));
  EXPECT_EQ(small.num_people(), 2);
  EXPECT_EQ(small.frames_learned(at(frames_->Frame(0, Truth(0)), 0.0)), 0);
  EXPECT_EQ(small.frames_learned(at(frames_->Frame(0, Truth(0)), 6.0)), 1);
}

TEST_F(TextureCueTest, ConcurrentCallsGiveTheSerialTerms) {
  TextureCueOptions options;
  options.delay = 1;
  TextureCue cue(frames_->shape(), options);
  ASSERT_TRUE(cue.SetClasses(HandClasses()));
  cue.Learn(frames_->Frame(0, Truth(0)), Truth(0));
  const PersonFrame frame = frames_->Frame(1, Truth(1));
  std::mt19937 rng(testing::TestSeed());
  std::normal_distribution<double> noise(0.0, 1.0);
  std::vector<Hypothesis> hyps;
  for (int h = 0; h < 64; ++h) {
    sq::UpperBodyPose p = h % 2 ? Turned(Truth(1)) : Truth(1);
    for (int i = 3; i < sq::kUpperBodyPoseDim; ++i) p[i] += 10 * kDeg * noise(rng);
    hyps.push_back(Hyp(p));
  }
  const std::vector<exemplar::EdgePoint> none;
  std::vector<double> serial(hyps.size()), parallel(hyps.size());
  for (std::size_t h = 0; h < hyps.size(); ++h) serial[h] = cue.LogTerm(frame, 0, hyps[h], none);
  std::vector<std::thread> threads;
  for (int k = 0; k < 4; ++k)
    threads.emplace_back([&, k] {
      for (std::size_t h = static_cast<std::size_t>(k); h < hyps.size(); h += 4)
        parallel[h] = cue.LogTerm(frame, 0, hyps[h], none);
    });
  for (std::thread& t : threads) t.join();
  for (std::size_t h = 0; h < hyps.size(); ++h) EXPECT_EQ(parallel[h], serial[h]) << h;
}

TEST_F(TextureCueTest, TimePerHypothesis) {
  TextureCueOptions options;
  options.delay = 1;
  TextureCue cue(frames_->shape(), options);
  ASSERT_TRUE(cue.SetClasses(HandClasses()));
  cue.Learn(frames_->Frame(0, Truth(0)), Truth(0));
  const PersonFrame frame = frames_->Frame(1, Truth(1));
  std::mt19937 rng(testing::TestSeed());
  std::normal_distribution<double> noise(0.0, 1.0);
  std::vector<Hypothesis> hyps;
  for (int h = 0; h < 300; ++h) {
    sq::UpperBodyPose p = Truth(1);
    for (int i = 0; i < 3; ++i) p[i] += 0.05 * noise(rng);
    for (int i = 3; i < sq::kUpperBodyPoseDim; ++i) p[i] += 15 * kDeg * noise(rng);
    hyps.push_back(Hyp(p));
  }
  const std::vector<exemplar::EdgePoint> none;
  double sum = 0;
  const auto t0 = std::chrono::steady_clock::now();
  const std::clock_t cpu0 = std::clock();
  for (const Hypothesis& h : hyps)
    for (int v = 0; v < 3; ++v) sum += cue.LogTerm(frame, v, h, none);
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const double cpu_seconds = static_cast<double>(std::clock() - cpu0) / CLOCKS_PER_SEC;
  std::cout << "texture cue: " << 1e3 * seconds / hyps.size() << " ms wall, "
            << 1e3 * cpu_seconds / hyps.size() << " ms CPU per hypothesis (3 views, one thread)\n";
  EXPECT_TRUE(std::isfinite(sum));
  EXPECT_LT(sum, 0);
}

// A rendered synthetic scene (the generator's clothing textures, lighting
// and sensor noise) through the pre-processing with colour crops, as the
// recogniser's views: the texture learned on the true poses of the first
// frames tells the truth of a later frame from the torso turned by 180 or
// 90 degrees, and the term reaches the rendering verifier's ranking.
TEST(TextureCueScene, SyntheticSubjectThroughPreprocessingAndTheRenderVerifier) {
  testing::TempDir dir;
  SynthOptions so;
  so.out_dir = dir.path() / "scene";
  so.frames = 6;
  so.seed = 21;
  so.width = 390;
  so.height = 290;
  so.clutter = 0;
  so.shape_spread_cm = 0;  // the generic body
  so.background_frames = 0;
  GenerateScene(so);
  const Dataset ds = Dataset::Open(so.out_dir);
  const std::vector<FrameRecord> truth = ds.LoadGroundTruth();
  const sq::BodyShape shape = sq::BodyShape::Generic();
  PreprocessOptions po = PipelineConfig::DefaultPreprocess();
  po.keep_colour_crop = true;
  Preprocessor pre(ds.calibration().cameras, po);
  std::vector<FramePreprocessing> kept;  // the crops the frames point into
  struct Item {
    PersonFrame frame;
    sq::UpperBodyPose truth;
  };
  std::vector<Item> items;
  for (int f = 0; f < so.frames; ++f) {
    std::vector<cv::Mat> masks;
    for (int c = 0; c < ds.NumCameras(); ++c) masks.push_back(ds.LoadMask(c, f));
    kept.push_back(pre.ProcessMasks(f, ds.LoadFrame(f), masks));
    ASSERT_EQ(kept.back().blobs.size(), 1u) << "frame " << f;
    const PersonBlob& blob = kept.back().blobs[0];
    Item item;
    item.frame.frame = f;
    item.frame.shape = &shape;
    item.frame.foot_point = blob.foot_point;
    for (std::size_t v = 0; v < blob.crops.size(); ++v) {
      const ViewCrop& c = blob.crops[v];
      if (!c.visible) continue;
      PersonView pv;  // as Recogniser::MakeViews
      pv.camera_index = static_cast<int>(v);
      pv.camera = &pre.cameras()[v];
      pv.scale = c.scale;
      pv.features =
          exemplar::ComputeViewFeatures(c.grey, c.mask, c.scaled_roi, exemplar::FeatureOptions{});
      pv.colour = c.colour;
      item.frame.views.push_back(std::move(pv));
    }
    ASSERT_GE(item.frame.views.size(), 2u);
    const PersonRecord* t = NearestTruth(truth.at(static_cast<std::size_t>(f)), blob.foot_point);
    ASSERT_NE(t, nullptr);
    item.truth = sq::UpperBodyPose(t->full_pose.vector().head<sq::kUpperBodyPoseDim>());
    items.push_back(std::move(item));
  }

  TextureCueOptions options;
  options.delay = 4;
  auto cue = std::make_shared<TextureCue>(shape, options);
  ASSERT_TRUE(cue->SetClasses(HandClasses()));
  for (int f = 0; f < 4; ++f) cue->Learn(items[f].frame, items[f].truth);
  EXPECT_GT(cue->model().NumPresent(), adapt::NumTexels() / 2);
  for (int f = 4; f < so.frames; ++f) {
    const Item& it = items[f];
    sq::UpperBodyPose rotated = it.truth;
    rotated[pi::kTorsoPsi] += 90 * kDeg;
    const adapt::TextureMatch m_true = cue->Match(it.frame, it.truth);
    const adapt::TextureMatch m_turned = cue->Match(it.frame, Turned(it.truth));
    const adapt::TextureMatch m_rotated = cue->Match(it.frame, rotated);
    std::cout << "frame " << f << ": texture score true " << m_true.score << " (" << m_true.common
              << " texels), turned " << m_turned.score << ", rotated " << m_rotated.score << "\n";
    EXPECT_GT(m_true.common, 500);
    EXPECT_LT(m_true.score, 0.5 * m_turned.score);
    EXPECT_LT(m_true.score, 0.5 * m_rotated.score);

    // Through the rendering verifier: log_score = log_render + the cue.
    RenderVerifier verifier(RenderVerifierOptions{}, shape);
    verifier.AddCue(cue);
    std::vector<Hypothesis> hyps{Hyp(it.truth), Hyp(Turned(it.truth)), Hyp(rotated)};
    for (std::size_t k = 0; k < hyps.size(); ++k) {
      hyps[k].key = k + 1;
      FillLocations(shape, &hyps[k]);
    }
    verifier.Verify(it.frame, &hyps);
    ASSERT_EQ(hyps.size(), 3u);
    double true_term = 0, worst_other = -1e300;
    for (const Hypothesis& h : hyps) {
      const double term = cue->LogTerm(it.frame, 0, h, {});
      EXPECT_NEAR(h.log_score - h.log_render, term, 1e-9) << "key " << h.key;
      EXPECT_LT(term, 0.0);
      if (h.key == 1) {
        true_term = term;
      } else {
        worst_other = std::max(worst_other, term);
      }
    }
    EXPECT_GT(true_term, worst_other + 2.0);
  }

  // Cost: the rendering verifier on 200 hypotheses without and with the cue.
  std::mt19937 rng(testing::TestSeed());
  std::normal_distribution<double> noise(0.0, 1.0);
  std::vector<Hypothesis> many;
  for (int k = 0; k < 200; ++k) {
    sq::UpperBodyPose p = items[5].truth;
    for (int i = 0; i < 3; ++i) p[i] += 0.05 * noise(rng);
    for (int i = 3; i < sq::kUpperBodyPoseDim; ++i) p[i] += 15 * kDeg * noise(rng);
    many.push_back(Hyp(p));
    many.back().key = static_cast<std::uint64_t>(k + 1);
    FillLocations(shape, &many.back());
  }
  RenderVerifier plain(RenderVerifierOptions{}, shape), with_cue(RenderVerifierOptions{}, shape);
  with_cue.AddCue(cue);
  auto time_ms = [&](RenderVerifier& verifier) {
    std::vector<Hypothesis> hyps = many;
    const auto t0 = std::chrono::steady_clock::now();
    verifier.Verify(items[5].frame, &hyps);
    return 1e3 * std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() /
           static_cast<double>(many.size());
  };
  time_ms(with_cue);  // warm-up (thread-local scenes)
  const double t_plain = time_ms(plain), t_cue = time_ms(with_cue);
  std::cout << "rendering verifier: " << t_plain << " ms per hypothesis without the cue, " << t_cue
            << " ms with it (wall, all threads)\n";
}

}  // namespace
}  // namespace mvpose
