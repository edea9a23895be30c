#include "mvpose/exemplar/tree_builder.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <functional>
#include <iostream>
#include <limits>
#include <map>
#include <memory>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "mvpose/exemplar/chamfer.h"
#include "mvpose/exemplar/exemplar_renderer.h"
#include "mvpose/exemplar/pose_space.h"
#include "mvpose/exemplar/tree_file.h"
#include "mvpose/sq/body.h"
#include "exemplar_test_utils.h"
#include "test_utils.h"

namespace mvpose::exemplar {
namespace {

using mvpose::testing::kNoParent;

// One tiny tree per test binary (building it is the expensive part).
struct TinyTree {
  sq::BodyShape shape = sq::BodyShape::Generic();
  TreeBuildOptions options;
  TreeBuildReport report;
  TreeData data;
  std::unique_ptr<ExemplarTree> tree;
  double seconds = 0;
  std::vector<std::uint32_t> parent;  // per node, kNoParent for level 1
  std::int64_t progress_calls = 0;
};

const TinyTree& Tiny() {
  static const TinyTree* tiny = [] {
    auto* t = new TinyTree;
    t->options = TreeBuildOptions::Preset("tiny");
    t->options.threads = 2;
    const auto t0 = std::chrono::steady_clock::now();
    t->data = BuildTree(t->shape, t->options, &t->report,
                        [t](const std::string&, std::int64_t, std::int64_t) { ++t->progress_calls; });
    t->seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    t->tree = std::make_unique<ExemplarTree>(ExemplarTree::FromData(t->data));
    t->parent = mvpose::testing::ParentsByScan(*t->tree);
    std::cout << "[ tiny     ] built in " << t->seconds << " s (2 threads)\n"
              << t->report.ToString() << std::endl;
    return t;
  }();
  return *tiny;
}

// Every pose key under node `i` (its sub-tree's leaves' poses).
void CollectPoses(const ExemplarTree& tree, std::uint32_t i, std::vector<std::uint64_t>* out) {
  const TreeNode& n = tree.nodes()[i];
  if (n.num_children == 0) {
    const auto p = tree.poses(n);
    out->insert(out->end(), p.begin(), p.end());
    return;
  }
  for (std::uint32_t c = 0; c < n.num_children; ++c) CollectPoses(tree, n.first_child + c, out);
}

void ExpectSameData(const TreeData& a, const TreeData& b, const std::string& what) {
  SCOPED_TRACE(what);
  EXPECT_EQ(a.build_parameters_json, b.build_parameters_json);
  EXPECT_EQ(a.shape_hash, b.shape_hash);
  EXPECT_EQ(a.level_begin, b.level_begin);
  EXPECT_TRUE(a.nodes == b.nodes) << "nodes differ (" << a.nodes.size() << " vs " << b.nodes.size() << ")";
  EXPECT_TRUE(a.points == b.points) << "points differ (" << a.points.size() << " vs " << b.points.size() << ")";
  EXPECT_EQ(a.leaf_pose_keys, b.leaf_pose_keys);
  EXPECT_TRUE(a.pose_to_leaf == b.pose_to_leaf);
}

TEST(TreeBuilder, LevelSizesReportAndTime) {
  const TinyTree& t = Tiny();
  const ExemplarTree& tree = *t.tree;
  ASSERT_EQ(tree.num_levels(), 4);
  std::cout << "[ levels   ]";
  for (int l = 1; l <= 4; ++l) {
    std::cout << " " << tree.level(l).size();
    EXPECT_EQ(static_cast<std::int64_t>(tree.level(l).size()), t.report.nodes_per_level[l - 1]) << "level " << l;
    EXPECT_GT(tree.level(l).size(), 0u);
    // The tree widens downwards (every inner node has >= 1 child, and the
    // tiny preset's group sizes are > 1).
    if (l > 1) {
      EXPECT_GT(tree.level(l).size(), tree.level(l - 1).size()) << "level " << l;
    }
  }
  std::cout << " nodes, " << tree.num_poses() << " poses, build " << t.seconds << " s" << std::endl;
  const PoseSpace space(t.options.pose_space, t.shape);
  const PoseSpace::Report counted = space.Count();
  EXPECT_EQ(static_cast<std::uint64_t>(t.report.poses), counted.allowable);
  EXPECT_EQ(tree.num_poses(), counted.allowable);
  EXPECT_DOUBLE_EQ(t.report.mean_poses_per_leaf,
                   static_cast<double>(counted.allowable) / static_cast<double>(tree.level(4).size()));
  EXPECT_GT(t.progress_calls, 0);
  EXPECT_LE(t.report.seconds_enumerate + t.report.seconds_top + t.report.seconds_assign +
                t.report.seconds_subtrees,
            t.report.seconds_total + 1e-6);
  EXPECT_EQ(tree.shape_hash(), ShapeHash(t.shape));
}

TEST(TreeBuilder, EveryAllowablePoseIsInExactlyOneLeaf) {
  const TinyTree& t = Tiny();
  const ExemplarTree& tree = *t.tree;
  const PoseSpace space(t.options.pose_space, t.shape);
  const std::vector<std::uint64_t> allowable = space.EnumerateAllowable();
  ASSERT_FALSE(allowable.empty());

  // Leaf lists: their union is the allowable set, each key once.
  std::map<std::uint64_t, std::uint32_t> leaf_of;
  std::int64_t listed = 0;
  for (std::uint32_t i = tree.level_begin(4); i < tree.nodes().size(); ++i) {
    for (std::uint64_t k : tree.poses(tree.nodes()[i])) {
      ++listed;
      EXPECT_TRUE(leaf_of.emplace(k, i).second) << "pose " << k << " is in two leaves";
    }
  }
  EXPECT_EQ(listed, static_cast<std::int64_t>(allowable.size()));
  std::vector<std::uint64_t> union_keys;
  for (const auto& [k, leaf] : leaf_of) union_keys.push_back(k);
  EXPECT_EQ(union_keys, allowable);

  // FindLeaf agrees with the lists.
  int mismatches = 0;
  for (std::uint64_t k : allowable) {
    const auto found = tree.FindLeaf(k);
    const auto it = leaf_of.find(k);
    if (!found || it == leaf_of.end() || *found != it->second) ++mismatches;
  }
  EXPECT_EQ(mismatches, 0);
  // A key that is not allowable is in no leaf.
  std::uint64_t missing = 0;
  while (std::binary_search(allowable.begin(), allowable.end(), missing)) ++missing;
  EXPECT_FALSE(tree.FindLeaf(missing).has_value());
  EXPECT_FALSE(tree.FindLeaf(space.RawSize()).has_value());
}

TEST(TreeBuilder, LeavesOnlyAtLevel4AndInnerNodesHaveChildren) {
  const TinyTree& t = Tiny();
  const ExemplarTree& tree = *t.tree;
  std::vector<int> parents(tree.nodes().size(), 0);
  for (std::uint32_t i = 0; i < tree.nodes().size(); ++i) {
    const TreeNode& n = tree.nodes()[i];
    SCOPED_TRACE("node " + std::to_string(i));
    const int expected_level = i < tree.level_begin(2) ? 1 : i < tree.level_begin(3) ? 2 : i < tree.level_begin(4) ? 3 : 4;
    EXPECT_EQ(n.level, expected_level);
    EXPECT_GT(n.num_points, 0u);
    if (n.level == 4) {
      EXPECT_EQ(n.num_children, 0u);
      EXPECT_GT(n.num_poses, 0u);
    } else {
      EXPECT_GT(n.num_children, 0u);
      EXPECT_EQ(n.num_poses, 0u);
      for (std::uint32_t c = 0; c < n.num_children; ++c) {
        ASSERT_LT(n.first_child + c, tree.nodes().size());
        EXPECT_EQ(tree.nodes()[n.first_child + c].level, n.level + 1);
        ++parents[n.first_child + c];
      }
    }
  }
  for (std::uint32_t i = tree.level_begin(2); i < tree.nodes().size(); ++i)
    EXPECT_EQ(parents[i], 1) << "node " << i << " must have exactly one parent";
  for (std::uint32_t i = 0; i < tree.level_begin(2); ++i) EXPECT_EQ(parents[i], 0);
}

TEST(TreeBuilder, PrototypesAreMembersOfTheirSubtree) {
  const TinyTree& t = Tiny();
  const ExemplarTree& tree = *t.tree;
  int violations = 0;
  for (std::uint32_t i = 0; i < tree.nodes().size(); ++i) {
    const TreeNode& n = tree.nodes()[i];
    std::vector<std::uint64_t> under;
    CollectPoses(tree, i, &under);
    if (std::find(under.begin(), under.end(), n.prototype_key) == under.end()) {
      ++violations;
      ADD_FAILURE() << "level-" << n.level << " node " << i << ": prototype " << n.prototype_key
                    << " is not a pose of its sub-tree";
    }
    // Via FindLeaf: the prototype's leaf descends from the node.
    const auto leaf = tree.FindLeaf(n.prototype_key);
    ASSERT_TRUE(leaf.has_value()) << "node " << i;
    std::uint32_t a = *leaf;
    while (a != kNoParent && a != i) a = t.parent[a];
    EXPECT_EQ(a, i) << "node " << i << ": the prototype's leaf is not below it";
  }
  EXPECT_EQ(violations, 0);
}

// Correction "non-optimal prototypes" (exemplar.md §5): a level-3 node's
// exemplar is the medoid of its leaves' exemplars.
TEST(TreeBuilder, Level3PrototypeIsTheMedoidOfItsLeaves) {
  const TinyTree& t = Tiny();
  const ExemplarTree& tree = *t.tree;
  const TreeBuildOptions& o = t.options;
  int checked = 0;
  for (const TreeNode& n : tree.level(3)) {
    const auto kids = tree.children(n);
    bool is_child_prototype = false;
    for (const TreeNode& c : kids) is_child_prototype |= c.prototype_key == n.prototype_key;
    EXPECT_TRUE(is_child_prototype) << "level-3 node " << tree.index_of(n);
    if (kids.size() < 3) continue;
    std::vector<OrientedDistanceTransform> dts;
    for (const TreeNode& c : kids)
      dts.push_back(ExemplarDistanceTransform(tree.points(c), o.view.orientation_bins, o.orientation_tolerance_bins,
                                              o.dt_truncation, o.dt_margin));
    std::vector<double> sums(kids.size(), 0.0);
    for (std::size_t a = 0; a < kids.size(); ++a)
      for (std::size_t b = 0; b < kids.size(); ++b)
        if (a != b) sums[a] += ChamferBetween(tree.points(kids[a]), dts[a], tree.points(kids[b]), dts[b]);
    const double best = *std::min_element(sums.begin(), sums.end());
    for (std::size_t a = 0; a < kids.size(); ++a) {
      if (kids[a].prototype_key != n.prototype_key) continue;
      // Float sums in another order: 1e-4 relative.
      EXPECT_LE(sums[a], best * (1 + 1e-4) + 1e-6) << "level-3 node " << tree.index_of(n);
    }
    ++checked;
  }
  EXPECT_GT(checked, 0);
}

TEST(TreeBuilder, TopIsTheLevel1Ancestor) {
  const TinyTree& t = Tiny();
  const ExemplarTree& tree = *t.tree;
  for (std::uint32_t i = 0; i < tree.nodes().size(); ++i) {
    std::uint32_t a = i;
    while (t.parent[a] != kNoParent) a = t.parent[a];
    ASSERT_LT(a, tree.level_begin(2));
    EXPECT_EQ(tree.nodes()[i].top, a - tree.level_begin(1)) << "node " << i;
  }
}

TEST(TreeBuilder, NodePointsAreTheRenderedPrototype) {
  const TinyTree& t = Tiny();
  const ExemplarTree& tree = *t.tree;
  const PoseSpace space(t.options.pose_space, t.shape);
  const ExemplarRenderer renderer(t.shape, t.options.view);
  int mismatches = 0;
  for (std::uint32_t i = 0; i < tree.nodes().size(); ++i) {
    const TreeNode& n = tree.nodes()[i];
    const std::vector<EdgePoint> rendered = renderer.Render(space.PoseOf(n.prototype_key));
    const auto stored = tree.points(n);
    if (!std::equal(stored.begin(), stored.end(), rendered.begin(), rendered.end())) {
      if (++mismatches <= 5)
        ADD_FAILURE() << "node " << i << " (level " << n.level << "): " << stored.size()
                      << " stored points differ from the " << rendered.size() << " rendered ones";
    }
  }
  EXPECT_EQ(mismatches, 0);
}

// On a quarter of the tiny pose space (two torso headings) to keep the
// binary fast: same code paths, two builds with equal options (but for the
// thread count, which is not a build parameter).
TEST(TreeBuilder, DeterministicAndIndependentOfThreads) {
  const TinyTree& t = Tiny();
  TreeBuildOptions o = t.options;
  o.pose_space.torso_psi = AngleGrid{-180, 0, 2};
  o.top_exemplars = 100;
  std::vector<TreeData> builds;
  for (int threads : {1, 2}) {
    o.threads = threads;
    const auto t0 = std::chrono::steady_clock::now();
    builds.push_back(BuildTree(t.shape, o));
    std::cout << "[ quarter  ] " << threads << " thread(s): " << builds.back().nodes.size() << " nodes, "
              << builds.back().leaf_pose_keys.size() << " poses, "
              << std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() << " s"
              << std::endl;
  }
  ASSERT_GT(builds[0].level_begin.size(), 4u);
  EXPECT_GT(builds[0].level_begin[4] - builds[0].level_begin[3], 10u);  // a real tree, not a trivial one
  ExpectSameData(builds[0], builds[1], "threads 1 vs 2");
}

TEST(TreeBuilder, FileRoundTrip) {
  const TinyTree& t = Tiny();
  mvpose::testing::TempDir dir;
  const auto path = dir.path() / "tiny.mvptree";
  ExemplarTree::Write(path, t.data);
  TreeOpenOptions open;
  open.expected_shape_hash = ShapeHash(t.shape);
  const ExemplarTree opened = ExemplarTree::Open(path, open);
  EXPECT_GT(opened.file_bytes(), 0u);
  ExpectSameData(opened.ToData(), t.data, "written and opened");
  for (std::uint64_t k : {t.data.pose_to_leaf.front().key, t.data.pose_to_leaf.back().key})
    EXPECT_EQ(opened.FindLeaf(k), t.tree->FindLeaf(k));
  // The recorded build options come back.
  const TreeBuildOptions back = BuildOptionsOf(opened);
  EXPECT_EQ(back.ToJson(), t.options.ToJson());
  // Another shape is rejected.
  TreeOpenOptions wrong;
  wrong.expected_shape_hash = ShapeHash(t.shape) ^ 1u;
  EXPECT_THROW(ExemplarTree::Open(path, wrong), std::runtime_error);
}

// Every field of TreeBuildOptions that determines the tree.
void ExpectSameBuildOptions(const TreeBuildOptions& a, const TreeBuildOptions& b) {
  EXPECT_EQ(a.preset, b.preset);
  EXPECT_EQ(a.pose_space.ToJson(), b.pose_space.ToJson());
  EXPECT_EQ(a.view.pixels_per_metre, b.view.pixels_per_metre);
  EXPECT_EQ(a.view.elevation_deg, b.view.elevation_deg);
  EXPECT_EQ(a.view.orientation_bins, b.view.orientation_bins);
  EXPECT_EQ(a.view.mesh_spacing, b.view.mesh_spacing);
  EXPECT_EQ(a.view.blur_sigma, b.view.blur_sigma) << "view.blur_sigma changes the exemplars' orientations";
  EXPECT_EQ(a.orientation_tolerance_bins, b.orientation_tolerance_bins);
  EXPECT_EQ(a.dt_truncation, b.dt_truncation);
  EXPECT_EQ(a.dt_margin, b.dt_margin);
  EXPECT_EQ(a.top_exemplars, b.top_exemplars);
  EXPECT_EQ(a.branching, b.branching);
  EXPECT_EQ(a.leaf_group_size, b.leaf_group_size);
  EXPECT_EQ(a.min_group_fraction, b.min_group_fraction);
  EXPECT_EQ(a.max_group_fraction, b.max_group_fraction);
  EXPECT_EQ(a.screen_stride, b.screen_stride);
  EXPECT_EQ(a.screen_candidates, b.screen_candidates);
  EXPECT_EQ(a.subsample, b.subsample);
  EXPECT_EQ(a.clustering_iterations, b.clustering_iterations);
  EXPECT_EQ(a.seed, b.seed);
}

TEST(TreeBuilder, OptionsJsonRoundTrip) {
  for (const char* preset : {"tiny", "default", "reference"}) {
    SCOPED_TRACE(preset);
    const TreeBuildOptions o = TreeBuildOptions::Preset(preset);
    EXPECT_TRUE(o.IsValid());
    ExpectSameBuildOptions(TreeBuildOptions::FromJson(o.ToJson(), "test"), o);
  }
  // Every field away from its default.
  TreeBuildOptions o = TreeBuildOptions::Preset("tiny");
  o.preset = "custom";
  o.pose_space.collision_margin = 0.05;
  o.view.pixels_per_metre = 71.25;
  o.view.elevation_deg = 9.5;
  o.view.orientation_bins = 12;
  o.view.mesh_spacing = 0.0125;
  o.view.blur_sigma = 1.75;
  o.orientation_tolerance_bins = 2;
  o.dt_truncation = 21.5f;
  o.dt_margin = 15;
  o.top_exemplars = 123;
  o.branching = 7;
  o.leaf_group_size = 9;
  o.min_group_fraction = 0.25;
  o.max_group_fraction = 2.5;
  o.screen_stride = 4;
  o.screen_candidates = 0;
  o.subsample = {4, 3, 2, 1};
  o.clustering_iterations = 9;
  o.seed = 4000000000u;
  ASSERT_TRUE(o.IsValid());
  const TreeBuildOptions back = TreeBuildOptions::FromJson(o.ToJson(), "test");
  ExpectSameBuildOptions(back, o);
  EXPECT_EQ(back.ToJson(), o.ToJson());

  // Bad JSON: the source name is in the message.
  try {
    TreeBuildOptions::FromJson("{\"preset\": \"tiny\"}", "my-tree.json");
    ADD_FAILURE() << "missing fields accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("my-tree.json"), std::string::npos) << e.what();
  }
  EXPECT_THROW(TreeBuildOptions::FromJson("not json", "x"), std::runtime_error);
}

TEST(TreeBuilder, InvalidOptionsThrow) {
  const sq::BodyShape shape = sq::BodyShape::Generic();
  EXPECT_THROW(TreeBuildOptions::Preset("huge"), std::invalid_argument);
  const std::vector<std::pair<std::string, std::function<void(TreeBuildOptions*)>>> cases = {
      {"top_exemplars", [](TreeBuildOptions* o) { o->top_exemplars = 1; }},
      {"branching", [](TreeBuildOptions* o) { o->branching = 1; }},
      {"leaf_group_size", [](TreeBuildOptions* o) { o->leaf_group_size = 0; }},
      {"min_group_fraction", [](TreeBuildOptions* o) { o->min_group_fraction = 0; }},
      {"min_group_fraction", [](TreeBuildOptions* o) { o->min_group_fraction = 1.5; }},
      {"max_group_fraction", [](TreeBuildOptions* o) { o->max_group_fraction = 0.9; }},
      {"orientation_tolerance_bins", [](TreeBuildOptions* o) { o->orientation_tolerance_bins = -1; }},
      {"orientation_tolerance_bins", [](TreeBuildOptions* o) { o->orientation_tolerance_bins = o->view.orientation_bins; }},
      {"dt_truncation", [](TreeBuildOptions* o) { o->dt_truncation = 0; }},
      {"dt_truncation", [](TreeBuildOptions* o) { o->dt_truncation = std::numeric_limits<float>::infinity(); }},
      {"dt_margin", [](TreeBuildOptions* o) { o->dt_margin = -1; }},
      {"screen_stride", [](TreeBuildOptions* o) { o->screen_stride = 0; }},
      {"subsample", [](TreeBuildOptions* o) { o->subsample[2] = 0; }},
      {"clustering_iterations", [](TreeBuildOptions* o) { o->clustering_iterations = 0; }},
      {"threads", [](TreeBuildOptions* o) { o->threads = -1; }},
      {"pose space", [](TreeBuildOptions* o) { o->pose_space.elbow.values = 0; }},
      {"exemplar view", [](TreeBuildOptions* o) { o->view.pixels_per_metre = -1; }},
  };
  for (const auto& [field, mutate] : cases) {
    SCOPED_TRACE(field);
    TreeBuildOptions o = TreeBuildOptions::Preset("tiny");
    mutate(&o);
    std::string why;
    EXPECT_FALSE(o.IsValid(&why));
    EXPECT_NE(why.find(field), std::string::npos) << "message: " << why;
    const auto t0 = std::chrono::steady_clock::now();
    EXPECT_THROW(BuildTree(shape, o), std::invalid_argument);
    // Rejected up front, before any enumeration or rendering.
    EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 0.5);
  }
}

}  // namespace
}  // namespace mvpose::exemplar
