#include "mvpose/exemplar/clustering.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <numeric>
#include <random>
#include <set>
#include <vector>

#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include "test_utils.h"

namespace mvpose::exemplar {
namespace {

struct Point {
  float x, y;
};

std::function<float(int, int)> PointDistance(const std::vector<Point>& p) {
  return [&p](int i, int j) { return std::hypot(p[i].x - p[j].x, p[i].y - p[j].y); };
}

// Gaussian blobs (std 1) around centres 100 apart; labels[i] is the blob.
std::vector<Point> Blobs(const std::vector<int>& sizes, std::uint32_t seed, std::vector<int>* labels) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> noise(0.f, 1.f);
  std::vector<Point> pts;
  labels->clear();
  for (int b = 0; b < static_cast<int>(sizes.size()); ++b) {
    const float cx = 100.f * (b % 3), cy = 100.f * (b / 3);
    for (int i = 0; i < sizes[b]; ++i) {
      pts.push_back({cx + noise(rng), cy + noise(rng)});
      labels->push_back(b);
    }
  }
  // Shuffle so that item order carries no information.
  std::vector<int> order(pts.size());
  std::iota(order.begin(), order.end(), 0);
  std::shuffle(order.begin(), order.end(), rng);
  std::vector<Point> shuffled(pts.size());
  std::vector<int> shuffled_labels(pts.size());
  for (std::size_t i = 0; i < order.size(); ++i) {
    shuffled[i] = pts[order[i]];
    shuffled_labels[i] = (*labels)[order[i]];
  }
  *labels = shuffled_labels;
  return shuffled;
}

std::vector<Point> UniformPoints(int n, std::uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0.f, 100.f);
  std::vector<Point> p(n);
  for (auto& q : p) q = {u(rng), u(rng)};
  return p;
}

// Partition, ordering and bounds of a clustering of n items.
void ExpectWellFormed(const Clustering& c, int n, int min_size, int max_size) {
  ASSERT_EQ(c.prototypes.size(), c.members.size());
  std::vector<int> seen(n, 0);
  for (int g = 0; g < c.num_groups(); ++g) {
    const auto& m = c.members[g];
    EXPECT_GE(static_cast<int>(m.size()), min_size) << "group " << g;
    EXPECT_LE(static_cast<int>(m.size()), max_size) << "group " << g;
    EXPECT_TRUE(std::is_sorted(m.begin(), m.end())) << "group " << g;
    EXPECT_TRUE(std::binary_search(m.begin(), m.end(), c.prototypes[g])) << "group " << g;
    if (g > 0) {
      EXPECT_LT(c.prototypes[g - 1], c.prototypes[g]);
    }
    for (int i : m) {
      ASSERT_GE(i, 0);
      ASSERT_LT(i, n);
      ++seen[i];
    }
  }
  for (int i = 0; i < n; ++i) EXPECT_EQ(seen[i], 1) << "item " << i;
}

// Brute force: the prototype has the smallest mean distance to the other
// members, and no lower-indexed member ties with it.
void ExpectMedoids(const Clustering& c, const std::function<float(int, int)>& d) {
  for (int g = 0; g < c.num_groups(); ++g) {
    const auto& m = c.members[g];
    std::vector<double> sum(m.size(), 0.0);
    for (std::size_t a = 0; a < m.size(); ++a)
      for (std::size_t b = 0; b < m.size(); ++b)
        if (a != b) sum[a] += d(m[a], m[b]);
    const std::size_t best = std::min_element(sum.begin(), sum.end()) - sum.begin();
    EXPECT_EQ(c.prototypes[g], m[best]) << "group " << g << " of size " << m.size();
  }
}

TEST(Clustering, RecoversSeparatedGaussianClusters) {
  const std::uint32_t seed = testing::TestSeed();
  std::vector<int> labels;
  const auto pts = Blobs({40, 40, 40, 40, 40}, seed, &labels);
  const int n = static_cast<int>(pts.size());
  ClusteringOptions opt;
  opt.target_groups = 5;
  opt.min_group_size = 10;
  opt.max_group_size = 60;
  opt.seed = seed;
  const Clustering c = ClusterPartitional(n, PointDistance(pts), opt);
  ExpectWellFormed(c, n, opt.min_group_size, opt.max_group_size);
  ASSERT_EQ(c.num_groups(), 5);
  std::set<int> blobs;
  for (const auto& m : c.members) {
    EXPECT_EQ(m.size(), 40u);
    for (int i : m) EXPECT_EQ(labels[i], labels[m.front()]) << "group mixes blobs";
    blobs.insert(labels[m.front()]);
  }
  EXPECT_EQ(blobs.size(), 5u);
  ExpectMedoids(c, PointDistance(pts));
}

TEST(Clustering, SplitsOversizedAndMergesUndersizedClustersWithoutMixing) {
  const std::uint32_t seed = testing::TestSeed();
  std::vector<int> labels;
  // A large blob must be split (max 50), a tiny blob (4 < min 8) merged.
  const auto pts = Blobs({30, 30, 120, 4}, seed, &labels);
  const int n = static_cast<int>(pts.size());
  ClusteringOptions opt;
  opt.target_groups = 4;
  opt.min_group_size = 8;
  opt.max_group_size = 50;
  opt.seed = seed;
  const Clustering c = ClusterPartitional(n, PointDistance(pts), opt);
  ExpectWellFormed(c, n, opt.min_group_size, opt.max_group_size);
  int mixed = 0;
  for (const auto& m : c.members) {
    std::set<int> l;
    for (int i : m) l.insert(labels[i]);
    if (l.size() > 1) ++mixed;
    // Only the tiny blob may have been merged into another group.
    if (l.size() > 1) {
      EXPECT_TRUE(l.count(3)) << "a group mixes two large blobs";
    }
  }
  EXPECT_LE(mixed, 1);
  EXPECT_GE(c.num_groups(), 3 + 2);  // 120 items need at least 3 groups of <= 50
  ExpectMedoids(c, PointDistance(pts));
}

TEST(Clustering, BoundsRespectedForManySettings) {
  const std::uint32_t seed = testing::TestSeed();
  const auto pts = UniformPoints(400, seed);
  const auto d = PointDistance(pts);
  struct Case {
    int target, min_size, max_size;
  };
  for (const Case& k : {Case{10, 5, 12}, Case{3, 10, 19}, Case{200, 1, 3}, Case{0, 8, 15},
                        Case{1, 20, 40}, Case{400, 7, 13}, Case{2, 1, 1 << 30}}) {
    SCOPED_TRACE(::testing::Message() << "target " << k.target << " bounds [" << k.min_size << ", "
                                      << k.max_size << "]");
    ClusteringOptions opt;
    opt.target_groups = k.target;
    opt.min_group_size = k.min_size;
    opt.max_group_size = k.max_size;
    opt.seed = seed;
    const Clustering c = ClusterPartitional(400, d, opt);
    ExpectWellFormed(c, 400, k.min_size, k.max_size);
    ExpectMedoids(c, d);
  }
}

TEST(Clustering, SingleGroupAndEdgeCases) {
  const auto pts = UniformPoints(7, 3);
  ClusteringOptions opt;  // defaults: one group
  const Clustering c = ClusterPartitional(7, PointDistance(pts), opt);
  ASSERT_EQ(c.num_groups(), 1);
  ExpectWellFormed(c, 7, 7, 7);
  ExpectMedoids(c, PointDistance(pts));
  EXPECT_EQ(ClusterPartitional(0, PointDistance(pts), opt).num_groups(), 0);
  const Clustering one = ClusterPartitional(1, PointDistance(pts), opt);
  ASSERT_EQ(one.num_groups(), 1);
  EXPECT_EQ(one.prototypes[0], 0);
  EXPECT_EQ(one.GroupOfItems(1), std::vector<int>{0});
}

TEST(Clustering, DuplicatePointsAreHandled) {
  std::vector<Point> pts(30, Point{1.f, 1.f});
  for (int i = 0; i < 10; ++i) pts[i] = {50.f, 50.f};
  ClusteringOptions opt;
  opt.target_groups = 6;
  opt.min_group_size = 3;
  opt.max_group_size = 8;
  const Clustering c = ClusterPartitional(30, PointDistance(pts), opt);
  ExpectWellFormed(c, 30, 3, 8);
  ExpectMedoids(c, PointDistance(pts));
}

TEST(Clustering, DeterministicAndIndependentOfThreadCount) {
  const std::uint32_t seed = testing::TestSeed();
  const auto pts = UniformPoints(600, seed);
  ClusteringOptions opt;
  opt.target_groups = 40;
  opt.min_group_size = 6;
  opt.max_group_size = 25;
  opt.seed = seed + 1;
  auto run = [&](int threads) {
    tbb::task_arena arena(threads);
    Clustering c;
    arena.execute([&] { c = ClusterPartitional(600, PointDistance(pts), opt); });
    return c;
  };
  const Clustering a = run(1);
  const Clustering b = run(2);
  const Clustering c4 = run(4);
  const Clustering again = run(2);
  EXPECT_EQ(a.prototypes, b.prototypes);
  EXPECT_EQ(a.members, b.members);
  EXPECT_EQ(a.prototypes, c4.prototypes);
  EXPECT_EQ(a.members, c4.members);
  EXPECT_EQ(b.members, again.members);
  ExpectWellFormed(a, 600, opt.min_group_size, opt.max_group_size);
}

TEST(Clustering, MatrixVariantEqualsFunctionVariant) {
  const std::uint32_t seed = testing::TestSeed();
  const auto pts = UniformPoints(150, seed);
  const auto d = PointDistance(pts);
  ClusteringOptions opt;
  opt.target_groups = 12;
  opt.min_group_size = 5;
  opt.max_group_size = 20;
  opt.seed = seed;
  const std::vector<float> m = DistanceMatrix(150, d);
  const Clustering a = ClusterPartitional(150, d, opt);
  const Clustering b = ClusterPartitional(150, m, opt);
  EXPECT_EQ(a.prototypes, b.prototypes);
  EXPECT_EQ(a.members, b.members);
  EXPECT_THROW(ClusterPartitional(151, m, opt), std::invalid_argument);
}

TEST(Clustering, DistanceMatrixSymmetricZeroDiagonalEachPairOnce) {
  const auto pts = UniformPoints(57, 11);
  const auto d = PointDistance(pts);
  std::atomic<int> calls{0};
  std::atomic<int> bad_order{0};
  const auto m = DistanceMatrix(57, [&](int i, int j) {
    ++calls;
    if (i >= j) ++bad_order;
    return d(i, j);
  });
  ASSERT_EQ(m.size(), 57u * 57u);
  EXPECT_EQ(calls.load(), 57 * 56 / 2);
  EXPECT_EQ(bad_order.load(), 0);
  for (int i = 0; i < 57; ++i) {
    EXPECT_EQ(m[i * 57 + i], 0.f);
    for (int j = 0; j < 57; ++j) {
      EXPECT_EQ(m[i * 57 + j], m[j * 57 + i]);
      if (i != j) {
        EXPECT_EQ(m[i * 57 + j], d(std::min(i, j), std::max(i, j)));
      }
    }
  }
}

TEST(Clustering, AssignNearestSplitRangesEqualWholeRange) {
  const std::uint32_t seed = testing::TestSeed();
  const auto items = UniformPoints(1000, seed);
  auto protos = UniformPoints(37, seed + 7);
  protos[20] = protos[5];  // a duplicate: ties must go to the lower index
  auto dist = [&](std::int64_t i, int p) {
    return std::hypot(items[i].x - protos[p].x, items[i].y - protos[p].y);
  };
  std::vector<int> whole;
  std::vector<float> whole_d;
  AssignNearest(0, 1000, 37, dist, &whole, &whole_d);
  ASSERT_EQ(whole.size(), 1000u);
  std::vector<int> concat;
  std::vector<float> concat_d;
  for (auto [b, e] : {std::pair<int, int>{0, 333}, {333, 333}, {333, 700}, {700, 1000}}) {
    std::vector<int> part;
    std::vector<float> part_d;
    AssignNearest(b, e, 37, dist, &part, &part_d);
    ASSERT_EQ(part.size(), static_cast<std::size_t>(e - b));
    concat.insert(concat.end(), part.begin(), part.end());
    concat_d.insert(concat_d.end(), part_d.begin(), part_d.end());
  }
  EXPECT_EQ(concat, whole);
  EXPECT_EQ(concat_d, whole_d);
  for (int i = 0; i < 1000; ++i) {
    int best = 0;
    for (int p = 1; p < 37; ++p)
      if (dist(i, p) < dist(i, best)) best = p;
    EXPECT_EQ(whole[i], best) << "item " << i;
    EXPECT_EQ(whole_d[i], dist(i, best));
    EXPECT_NE(whole[i], 20);
  }
  std::vector<int> no_d;
  AssignNearest(10, 20, 37, dist, &no_d, nullptr);
  EXPECT_EQ(no_d, std::vector<int>(whole.begin() + 10, whole.begin() + 20));
}

TEST(Clustering, InvalidInputThrows) {
  const auto pts = UniformPoints(20, 1);
  const auto d = PointDistance(pts);
  ClusteringOptions opt;
  opt.min_group_size = 10;
  opt.max_group_size = 18;  // < 2 * 10 - 1
  std::string why;
  EXPECT_FALSE(opt.IsValid(&why));
  EXPECT_NE(why.find("max_group_size"), std::string::npos) << why;
  EXPECT_THROW(ClusterPartitional(20, d, opt), std::invalid_argument);
  opt.max_group_size = 19;
  EXPECT_TRUE(opt.IsValid());
  EXPECT_THROW(ClusterPartitional(9, d, opt), std::invalid_argument);  // n < min
  ClusteringOptions ok;
  ok.target_groups = 3;
  EXPECT_THROW(ClusterPartitional(20, [](int, int) { return std::nanf(""); }, ok),
               std::invalid_argument);
  EXPECT_THROW(ClusterPartitional(20, [](int, int) { return -1.f; }, ok), std::invalid_argument);
  std::vector<int> out;
  EXPECT_THROW(AssignNearest(5, 4, 3, [](std::int64_t, int) { return 1.f; }, &out, nullptr),
               std::invalid_argument);
  EXPECT_THROW(AssignNearest(0, 4, 0, [](std::int64_t, int) { return 1.f; }, &out, nullptr),
               std::invalid_argument);
}

}  // namespace
}  // namespace mvpose::exemplar
