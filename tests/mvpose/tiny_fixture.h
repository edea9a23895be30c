// The fixture of the suites that recognise with the tiny tree: a clean
// 4-frame synthetic scene (no clutter, the generic body, no noise) and the
// tiny tree built for the generic model, once per test binary; and a fast
// configuration (small K values).
#pragma once

#include <memory>
#include <vector>

#include "../test_utils.h"
#include "mvpose/dataset.h"
#include "mvpose/exemplar/tree_builder.h"
#include "mvpose/pipeline.h"
#include "mvpose/records.h"
#include "mvpose/synth.h"

namespace mvpose::testfx {

struct Fixture {
  sq::BodyShape shape = sq::BodyShape::Generic();
  std::unique_ptr<testing::TempDir> dir;
  std::unique_ptr<Dataset> dataset;
  std::unique_ptr<RecognitionModel> model;
  std::vector<FrameRecord> truth;
};

// Built once per binary (the tree is the expensive part); removed at exit.
inline const Fixture& Clean() {
  static const std::unique_ptr<Fixture> fx = [] {
    auto f = std::make_unique<Fixture>();
    f->dir = std::make_unique<testing::TempDir>();
    SynthOptions so;
    so.out_dir = f->dir->path() / "scene";
    so.frames = 4;
    so.seed = 5;
    so.clutter = 0;
    so.noise_sigma = 0;
    so.blur_sigma = 0;
    so.shape_spread_cm = 0;  // the subject is the generic model
    so.background_frames = 0;
    GenerateScene(so);
    f->dataset = std::make_unique<Dataset>(Dataset::Open(so.out_dir));
    f->truth = f->dataset->LoadGroundTruth();
    auto tree = std::make_shared<exemplar::ExemplarTree>(exemplar::ExemplarTree::FromData(
        exemplar::BuildTree(f->shape, exemplar::TreeBuildOptions::Preset("tiny"))));
    f->model = std::make_unique<RecognitionModel>(RecognitionModel::FromTree(tree, f->shape));
    return f;
  }();
  return *fx;
}


inline PipelineConfig FastConfig() {
  PipelineConfig c;
  c.Set("select.max_candidates", "3000");
  c.Set("verify_exemplar.max_keep", "400");
  c.Set("verify_render.max_keep", "200");
  c.Set("optimise.top", "10");
  c.Set("tracker.predictions", "40");
  c.Set("tracker.trajectories", "50");
  c.Set("tracker.delay", "2");
  return c;
}

}  // namespace mvpose::testfx
