// PipelineConfig: the key table shared by --set, JSON files and
// --print-config.
#include <stdexcept>
#include <string>

#include <gtest/gtest.h>

#include "mvpose/pipeline.h"

namespace mvpose {
namespace {

TEST(PipelineConfig, SetChangesTheFieldAndValuesShowsIt) {
  PipelineConfig c;
  EXPECT_EQ(c.Values().at("tracker.lambda"), "0.28");
  c.Set("tracker.lambda", "0.5");
  EXPECT_DOUBLE_EQ(c.tracker.lambda, 0.5);
  EXPECT_EQ(c.Values().at("tracker.lambda"), "0.5");
  c.Set("optimise.enabled", "false");
  EXPECT_FALSE(c.optimise);
  EXPECT_EQ(c.Values().at("optimise.enabled"), "false");
}

TEST(PipelineConfig, TextureKeysReachTheTextureCueOptions) {
  PipelineConfig c;
  EXPECT_EQ(c.Values().at("texture.rho"), "12.5");
  c.Set("texture.rho", "5");
  c.Set("texture.delay", "3");
  c.Set("texture.alpha", "0.2");
  c.Set("texture.initial_variance", "0.04");
  EXPECT_DOUBLE_EQ(c.texture.rho, 5.0);
  EXPECT_EQ(c.texture.delay, 3);
  EXPECT_DOUBLE_EQ(c.texture.model.alpha, 0.2);
  EXPECT_DOUBLE_EQ(c.texture.model.initial_variance, 0.04);
  EXPECT_TRUE(c.texture.IsValid());
  c.Set("texture.rho", "-1");  // the key table checks types; the cue checks ranges
  std::string why;
  EXPECT_FALSE(c.texture.IsValid(&why));
  EXPECT_NE(why.find("rho"), std::string::npos) << why;
}

TEST(PipelineConfig, BadKeysAndValuesAreRefusedWithTheKeyNamed) {
  PipelineConfig c;
  try {
    c.Set("tracker.lamda", "0.5");
    FAIL() << "an unknown key was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("tracker.lamda"), std::string::npos) << e.what();
  }
  EXPECT_THROW(c.Set("tracker.window", "2.5"), std::invalid_argument);
  EXPECT_THROW(c.Set("tracker.lambda", "nan"), std::invalid_argument);
  EXPECT_THROW(c.Set("optimise.enabled", "maybe"), std::invalid_argument);
  EXPECT_DOUBLE_EQ(c.tracker.lambda, 0.28);
}

TEST(PipelineConfig, ChoiceKeysTakeOneOfTheirNames) {
  PipelineConfig c;
  EXPECT_EQ(c.tracker.emission, TrackerOptions::Emission::kProbability);  // the default
  EXPECT_EQ(c.Values().at("tracker.emission"), "probability");
  c.Set("tracker.emission", "likelihood");
  EXPECT_EQ(c.tracker.emission, TrackerOptions::Emission::kLikelihood);
  EXPECT_EQ(c.Values().at("tracker.emission"), "likelihood");
  c.Set("tracker.emission", "probability");
  try {
    c.Set("tracker.emission", "posterior");
    FAIL() << "an unknown name was accepted";
  } catch (const std::invalid_argument& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("tracker.emission"), std::string::npos) << what;
    EXPECT_NE(what.find("likelihood, probability"), std::string::npos) << what;
  }
  EXPECT_EQ(c.tracker.emission, TrackerOptions::Emission::kProbability);
  c.Set("tracker.emission", "likelihood");
  EXPECT_EQ(c.tracker.emission, TrackerOptions::Emission::kLikelihood);
}

TEST(PipelineConfig, JsonRoundTripKeepsEveryValue) {
  PipelineConfig c;
  c.Set("tracker.emission", "likelihood");  // not the default
  c.Set("tracker.window", "30");
  c.Set("preprocess.background.closing_fraction", "0.02");
  c.Set("optimise.enabled", "false");
  const PipelineConfig back = PipelineConfig::FromJson(c.ToJson(), "config.json");
  EXPECT_EQ(back.Values(), c.Values());
  EXPECT_EQ(back.tracker.emission, TrackerOptions::Emission::kLikelihood);
  EXPECT_EQ(back.tracker.window, 30);
}

TEST(PipelineConfig, JsonErrorsNameTheSource) {
  auto message = [](const std::string& text) {
    try {
      PipelineConfig::FromJson(text, "my.json");
    } catch (const std::runtime_error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(message("{\"tracker.emission\": \"best\"}").find("my.json"), std::string::npos);
  EXPECT_NE(message("{\"tracker.window\": [1]}").find("my.json"), std::string::npos);
  EXPECT_NE(message("{\"tracker.window\": ").find("my.json"), std::string::npos);
  EXPECT_NE(message("[1, 2]").find("my.json"), std::string::npos);
  EXPECT_EQ(message("{\"tracker.emission\": \"likelihood\", \"tracker.window\": 20}"), "no error");
}

}  // namespace
}  // namespace mvpose
