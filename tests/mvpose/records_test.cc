#include "mvpose/records.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>
#include <nlohmann/json.hpp>

#include "mvpose/sq/body.h"
#include "mvpose/sq/kinematics.h"
#include "test_utils.h"

namespace mvpose {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

using mvpose::testing::TempDir;
using mvpose::testing::WriteText;
using mvpose::testing::ReadText;

using mvpose::testing::RuntimeErrorOf;

PersonRecord RandomPerson(std::mt19937& rng, int id) {
  std::uniform_real_distribution<double> u(-3.0, 3.0);
  PersonRecord p;
  p.id = id;
  for (int i = 0; i < sq::kFullBodyPoseDim; ++i) p.full_pose[i] = u(rng);
  p.position = p.full_pose.position();
  for (auto& l : p.locations) l = Eigen::Vector3d(u(rng), u(rng), u(rng));
  p.joints["left_elbow"] = Eigen::Vector3d(u(rng), u(rng), u(rng));
  p.joints["neck_base"] = Eigen::Vector3d(u(rng), u(rng), u(rng));
  p.score = u(rng);
  p.fit_residual = std::abs(u(rng));
  CandidateRecord c;
  for (int i = 0; i < sq::kFullBodyPoseDim; ++i) c.full_pose[i] = u(rng);
  c.position = Eigen::Vector3d(u(rng), u(rng), u(rng));
  for (auto& l : c.locations) l = Eigen::Vector3d(u(rng), u(rng), u(rng));
  c.has_locations = true;
  c.score = u(rng);
  c.probability = std::abs(u(rng)) / 3.0;
  c.trajectory_rank = 4;
  p.candidates.push_back(c);
  CandidateRecord upper;  // 17-D, no locations: position defaults to the pose's root
  for (int i = 0; i < sq::kUpperBodyPoseDim; ++i) upper.full_pose[i] = u(rng);
  upper.pose_dim = sq::kUpperBodyPoseDim;
  upper.position = upper.full_pose.position();
  upper.score = u(rng);
  p.candidates.push_back(upper);
  p.probability = 0.25;
  return p;
}

void ExpectSamePerson(const PersonRecord& a, const PersonRecord& b) {
  EXPECT_EQ(a.id, b.id);
  EXPECT_EQ(a.pose_dim, b.pose_dim);
  // Exact: the writer prints the shortest text that reads back to the same double.
  EXPECT_EQ(a.full_pose.vector(), b.full_pose.vector());
  EXPECT_EQ(a.position, b.position);
  for (int l = 0; l < sq::kNumLocations; ++l)
    EXPECT_EQ(a.locations[l], b.locations[l]) << "location " << l;
  EXPECT_EQ(a.joints, b.joints);
  EXPECT_EQ(a.score, b.score);
  EXPECT_EQ(a.fit_residual, b.fit_residual);
  ASSERT_EQ(a.candidates.size(), b.candidates.size());
  for (size_t i = 0; i < a.candidates.size(); ++i) {
    EXPECT_EQ(a.candidates[i].full_pose.vector(), b.candidates[i].full_pose.vector());
    EXPECT_EQ(a.candidates[i].score, b.candidates[i].score);
    EXPECT_EQ(a.candidates[i].pose_dim, b.candidates[i].pose_dim);
    EXPECT_EQ(a.candidates[i].position, b.candidates[i].position);
    EXPECT_EQ(a.candidates[i].has_locations, b.candidates[i].has_locations);
    if (a.candidates[i].has_locations) {
      for (int l = 0; l < sq::kNumLocations; ++l) EXPECT_EQ(a.candidates[i].locations[l], b.candidates[i].locations[l]);
    }
    EXPECT_EQ(a.candidates[i].probability, b.candidates[i].probability);
    EXPECT_EQ(a.candidates[i].trajectory_rank, b.candidates[i].trajectory_rank);
  }
  EXPECT_EQ(a.probability, b.probability);
}

// A valid line with all 8 locations, to be edited by the bad-input tests.
std::string LocationsText(const std::string& left_wrist_z = "0.3") {
  return "{\"torso\": [0, 0, 1], \"head\": [0, 0, 1.5], \"left_shoulder\": [0, 0.2, 1.3], "
         "\"left_elbow\": [0, 0.45, 1.3], \"left_wrist\": [0, 0.7, " +
         left_wrist_z +
         "], \"right_shoulder\": [0, -0.2, 1.3], \"right_elbow\": [0, -0.45, 1.3], "
         "\"right_wrist\": [0, -0.7, 1.3]}";
}

TEST(Records, LineRoundTripIsExact) {
  std::mt19937 rng(testing::TestSeed());
  FrameRecord r;
  r.frame = 17;
  r.people.push_back(RandomPerson(rng, 0));
  r.people.push_back(RandomPerson(rng, 3));
  r.people[1].score.reset();
  r.people[1].candidates.clear();
  const std::string line = FrameRecordToJsonLine(r);
  EXPECT_EQ(line.find('\n'), std::string::npos);
  const FrameRecord back = FrameRecordFromJsonLine(line, "test");
  EXPECT_EQ(back.frame, 17);
  ASSERT_EQ(back.people.size(), 2u);
  ExpectSamePerson(r.people[0], back.people[0]);
  ExpectSamePerson(r.people[1], back.people[1]);
  // The documented field names are present.
  const auto j = nlohmann::json::parse(line);
  EXPECT_EQ(j["people"][0]["pose"].size(), 17u);
  EXPECT_EQ(j["people"][0]["full_pose"].size(), 25u);
  EXPECT_TRUE(j["people"][0]["locations"].contains("right_wrist"));
  EXPECT_FALSE(j["people"][1].contains("score"));
}

TEST(Records, FileRoundTripAndBlankLines) {
  TempDir dir;
  std::mt19937 rng(testing::TestSeed());
  std::vector<FrameRecord> records(3);
  for (int f = 0; f < 3; ++f) {
    records[f].frame = 10 + f;
    if (f != 1) records[f].people.push_back(RandomPerson(rng, 0));  // frame 11: nobody
  }
  const fs::path path = dir.path() / "poses.jsonl";
  WriteFrameRecords(path, records);
  const std::string text = ReadText(path);
  EXPECT_EQ(std::count(text.begin(), text.end(), '\n'), 3);
  EXPECT_EQ(text.back(), '\n');
  // Blank lines (also with CR) are skipped.
  WriteText(path, "\n" + text.substr(0, text.find('\n') + 1) + "  \r\n\n" +
                      text.substr(text.find('\n') + 1));
  const std::vector<FrameRecord> back = ReadFrameRecords(path);
  ASSERT_EQ(back.size(), 3u);
  for (int f = 0; f < 3; ++f) {
    EXPECT_EQ(back[f].frame, 10 + f);
    ASSERT_EQ(back[f].people.size(), records[f].people.size());
    for (size_t k = 0; k < back[f].people.size(); ++k)
      ExpectSamePerson(records[f].people[k], back[f].people[k]);
  }
}

TEST(Records, FromModelCopiesLocationsAndJoints) {
  const sq::BodyShape shape = sq::BodyShape::Generic();
  sq::FullBodyPose pose = sq::FullBodyPose::Canonical({0.5, -1.0, 1.0});
  pose[sq::pose_index::kLeftElbow] = 0.7;
  const sq::PosedBody body = sq::PoseBody(shape, pose);
  const PersonRecord r = PersonRecord::FromModel(4, pose, body);
  EXPECT_EQ(r.id, 4);
  EXPECT_EQ(r.pose_dim, 25);
  EXPECT_EQ(r.position, Eigen::Vector3d(0.5, -1.0, 1.0));
  for (int l = 0; l < sq::kNumLocations; ++l) EXPECT_EQ(r.locations[l], body.locations[l]);
  ASSERT_EQ(r.joints.size(), static_cast<size_t>(sq::kNumJoints));
  EXPECT_EQ(r.joints.at("left_wrist"), body.JointOf(sq::Joint::kLeftWrist));
  EXPECT_EQ(r.joints.at("right_knee"), body.JointOf(sq::Joint::kRightKnee));
}

TEST(Records, OnlyUpperBodyPoseFillsCanonicalLegs) {
  std::string pose = "[1, 2, 1.1";
  for (int i = 3; i < 17; ++i) pose += ", " + std::to_string(0.1 * i);
  pose += "]";
  const std::string line = "{\"frame\": 3, \"people\": [{\"id\": 1, \"pose\": " + pose +
                           ", \"locations\": " + LocationsText() + "}]}";
  const FrameRecord r = FrameRecordFromJsonLine(line, "other_tool.jsonl:1");
  ASSERT_EQ(r.people.size(), 1u);
  const PersonRecord& p = r.people[0];
  EXPECT_EQ(p.pose_dim, 17);
  EXPECT_EQ(p.position, Eigen::Vector3d(1, 2, 1.1));  // from the pose's root
  EXPECT_DOUBLE_EQ(p.full_pose[16], 1.6);
  const sq::FullBodyPose canonical = sq::FullBodyPose::Canonical();
  for (int i = 17; i < 25; ++i) EXPECT_EQ(p.full_pose[i], canonical[i]) << "leg entry " << i;
  // Written back with "pose" only.
  const auto j = nlohmann::json::parse(FrameRecordToJsonLine(r));
  EXPECT_TRUE(j["people"][0].contains("pose"));
  EXPECT_FALSE(j["people"][0].contains("full_pose"));
}

TEST(Records, LocationsOnlyRecord) {
  const std::string line =
      "{\"frame\": 0, \"people\": [{\"id\": 0, \"locations\": " + LocationsText() + "}]}";
  const FrameRecord r = FrameRecordFromJsonLine(line, "x:1");
  EXPECT_EQ(r.people[0].pose_dim, 0);
  EXPECT_EQ(r.people[0].position, Eigen::Vector3d(0, 0, 1));  // the torso location
  const auto j = nlohmann::json::parse(FrameRecordToJsonLine(r));
  EXPECT_FALSE(j["people"][0].contains("pose"));
  EXPECT_FALSE(j["people"][0].contains("full_pose"));
}

TEST(Records, PoseMustAgreeWithFullPose) {
  std::string full = "[0, 0, 1";
  for (int i = 3; i < 25; ++i) full += ", 0.5";
  full += "]";
  std::string pose = "[0, 0, 1";
  for (int i = 3; i < 17; ++i) pose += (i == 9 ? ", 0.25" : ", 0.5");
  pose += "]";
  const std::string line = "{\"frame\": 0, \"people\": [{\"id\": 0, \"pose\": " + pose +
                           ", \"full_pose\": " + full + ", \"locations\": " + LocationsText() +
                           "}]}";
  EXPECT_THAT(RuntimeErrorOf([&] { FrameRecordFromJsonLine(line, "poses.jsonl:4"); }),
              HasSubstr("poses.jsonl:4: people[0].pose[9]: differs from full_pose[9]"));
}

struct BadLine {
  const char* name;
  std::string line;
  std::string expected;  // substring of the message
};

TEST(Records, BadInputNamesLineAndField) {
  const std::string good =
      "{\"frame\": 1, \"people\": [{\"id\": 0, \"locations\": " + LocationsText() + "}]}";
  const std::vector<BadLine> cases = {
      {"string nan",
       "{\"frame\": 2, \"people\": [{\"id\": 0, \"locations\": " + LocationsText("\"nan\"") + "}]}",
       "poses.jsonl:2: people[0].locations.left_wrist[2]: expected a finite number, got string "
       "\"nan\""},
      {"null",
       "{\"frame\": 2, \"people\": [{\"id\": 0, \"locations\": " + LocationsText("null") + "}]}",
       "poses.jsonl:2: people[0].locations.left_wrist[2]: expected a finite number, got null"},
      {"NaN literal",
       "{\"frame\": 2, \"people\": [{\"id\": 0, \"locations\": " + LocationsText("NaN") + "}]}",
       "poses.jsonl:2: JSON parse error"},
      {"overflow",
       "{\"frame\": 2, \"people\": [{\"id\": 0, \"locations\": " + LocationsText("1e999") + "}]}",
       "poses.jsonl:2: JSON parse error"},
      {"truncated", good.substr(0, good.size() / 2), "poses.jsonl:2: JSON parse error"},
      {"missing location",
       "{\"frame\": 2, \"people\": [{\"id\": 0, \"locations\": {\"torso\": [0, 0, 1]}}]}",
       "poses.jsonl:2: people[0].locations.head: missing"},
      {"short vector",
       "{\"frame\": 2, \"people\": [{\"id\": 0, \"position\": [1, 2], \"locations\": " +
           LocationsText() + "}]}",
       "poses.jsonl:2: people[0].position: expected an array of 3 numbers"},
      {"pose length",
       "{\"frame\": 2, \"people\": [{\"id\": 0, \"pose\": [1, 2, 3], \"locations\": " +
           LocationsText() + "}]}",
       "poses.jsonl:2: people[0].pose: expected an array of 17 numbers"},
      {"no people", "{\"frame\": 2}", "poses.jsonl:2: people: missing"},
      {"huge frame", "{\"frame\": 99999999999, \"people\": []}",
       "poses.jsonl:2: frame: expected an integer >= 0, got 99999999999 (too large)"},
      {"negative frame", "{\"frame\": -1, \"people\": []}",
       "poses.jsonl:2: frame: expected an integer >= 0"},
      {"fractional id",
       "{\"frame\": 2, \"people\": [{\"id\": 0.5, \"locations\": " + LocationsText() + "}]}",
       "poses.jsonl:2: people[0].id: expected an integer >= 0"},
      {"repeated id",
       "{\"frame\": 2, \"people\": [{\"id\": 0, \"locations\": " + LocationsText() +
           "}, {\"id\": 0, \"locations\": " + LocationsText() + "}]}",
       "poses.jsonl:2: people[1].id: person id 0 already used by people[0]"},
      {"joint string",
       "{\"frame\": 2, \"people\": [{\"id\": 0, \"locations\": " + LocationsText() +
           ", \"joints\": {\"left_knee\": [0, \"1\", 0]}}]}",
       "poses.jsonl:2: people[0].joints.left_knee[1]: expected a finite number"},
      {"repeated frame", good, "poses.jsonl:2: frame: frame 1 already given on line 1"},
      {"not an object", "[1, 2]", "poses.jsonl:2: expected an object"},
  };
  TempDir dir;
  const fs::path path = dir.path() / "poses.jsonl";
  for (const BadLine& c : cases) {
    WriteText(path, good + "\n" + c.line + "\n");
    const std::string msg = RuntimeErrorOf([&] { ReadFrameRecords(path); });
    EXPECT_THAT(msg, HasSubstr(c.expected)) << c.name;
    EXPECT_THAT(msg, HasSubstr(path.string())) << c.name;
  }
  // The good line alone reads.
  WriteText(path, good + "\n");
  EXPECT_EQ(ReadFrameRecords(path).size(), 1u);
}

TEST(Records, MissingFileIsNamed) {
  EXPECT_THAT(RuntimeErrorOf([] { ReadFrameRecords("/nonexistent/dir/poses.jsonl"); }),
              HasSubstr("/nonexistent/dir/poses.jsonl"));
}

TEST(Records, WriterRejectsNonFiniteAndDuplicates) {
  FrameRecord r;
  r.frame = 0;
  PersonRecord p;
  for (auto& l : p.locations) l.setZero();
  p.locations[static_cast<int>(sq::Location::kRightElbow)].y() = std::nan("");
  r.people.push_back(p);
  try {
    FrameRecordToJsonLine(r);
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("locations.right_elbow"));
  }
  r.people[0].locations[static_cast<int>(sq::Location::kRightElbow)].setZero();
  r.people.push_back(r.people[0]);
  EXPECT_THROW(FrameRecordToJsonLine(r), std::invalid_argument);  // repeated id
  r.people.pop_back();
  EXPECT_NO_THROW(FrameRecordToJsonLine(r));
  TempDir dir;
  EXPECT_THROW(WriteFrameRecords(dir.path() / "x.jsonl", {r, r}),
               std::invalid_argument);  // repeated frame
  EXPECT_FALSE(fs::exists(dir.path() / "x.jsonl"));
}

}  // namespace
}  // namespace mvpose
