// Scene document: round trip, strict validation naming the item and field, edits, and which
// fixtures each mode applies.
#include "telearm/station/scene.hpp"

#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>

using nlohmann::json;
using telearm::station::Scene;
using telearm::station::SceneItemKind;

namespace {

json full_scene() {
  return json::parse(R"({"version":1,"items":[
    {"id":"s1","kind":"keep_out_sphere","center_mm":[200,0,150],"radius_mm":40},
    {"id":"b1","kind":"keep_out_box","min_mm":[100,-50,0],"max_mm":[150,50,80]},
    {"id":"k1","kind":"keep_in_box","min_mm":[-400,-400,0],"max_mm":[400,400,500]},
    {"id":"p1","kind":"plane","point_mm":[0,0,100],"normal":[0,0,2]},
    {"id":"l1","kind":"line","point_mm":[0,0,100],"direction":[1,0,0]},
    {"id":"o1","kind":"object","shape":"box","size_mm":[40,40,40],"position_mm":[250,0,20],"zyx_deg":[30,0,0]},
    {"id":"o2","kind":"object","shape":"sphere","radius_mm":20,"position_mm":[0,250,20],"zyx_deg":[0,0,0]},
    {"id":"o3","kind":"object","shape":"cylinder","radius_mm":15,"height_mm":60,"position_mm":[0,-250,30],"zyx_deg":[0,10,0]}
  ]})");
}

std::string error_of(const json& doc) {
  try {
    Scene::from_json(doc, "test");
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST(Scene, RoundTripKeepsEveryItem) {
  const Scene s = Scene::from_json(full_scene());
  ASSERT_EQ(s.items().size(), 8u);
  const json again = s.to_json();
  const Scene t = Scene::from_json(again);
  ASSERT_EQ(t.items().size(), 8u);
  EXPECT_EQ(again, t.to_json());
  // The plane normal is stored normalised; the object's yaw survives.
  EXPECT_DOUBLE_EQ(again["items"][3]["normal"][2].get<double>(), 1.0);
  EXPECT_NEAR(again["items"][5]["zyx_deg"][0].get<double>(), 30.0, 1e-9);
  EXPECT_EQ(again["items"][7]["height_mm"].get<double>(), 60.0);
}

TEST(Scene, SaveAndLoadFile) {
  const std::string path = ::testing::TempDir() + "scene_test.json";
  Scene::from_json(full_scene()).save(path);
  EXPECT_EQ(Scene::load(path).to_json(), Scene::from_json(full_scene()).to_json());
  std::ofstream(path) << "{not json";
  EXPECT_THROW(Scene::load(path), std::runtime_error);
  std::remove(path.c_str());
  EXPECT_THROW(Scene::load(path), std::runtime_error);
}

TEST(Scene, BadItemsNameTheItemAndTheField) {
  json d = full_scene();
  d["items"][0]["radius_mm"] = -1;
  EXPECT_NE(error_of(d).find("items[0] (\"s1\")"), std::string::npos) << error_of(d);
  EXPECT_NE(error_of(d).find("radius_mm"), std::string::npos);

  d = full_scene();
  d["items"][1]["min_mm"] = {200, 0, 0};
  EXPECT_NE(error_of(d).find("min_mm"), std::string::npos) << error_of(d);

  d = full_scene();
  d["items"][3]["normal"] = {0, 0, 0};
  EXPECT_NE(error_of(d).find("non-zero"), std::string::npos) << error_of(d);

  d = full_scene();
  d["items"][2]["colour"] = "red";
  EXPECT_NE(error_of(d).find("unknown field \"colour\""), std::string::npos) << error_of(d);

  d = full_scene();
  d["items"][0].erase("center_mm");
  EXPECT_NE(error_of(d).find("missing field \"center_mm\""), std::string::npos) << error_of(d);

  d = full_scene();
  d["items"][0]["center_mm"] = {1, "x", 3};
  EXPECT_NE(error_of(d).find("center_mm\"[1]"), std::string::npos) << error_of(d);

  d = full_scene();
  d["items"][1]["id"] = "s1";
  EXPECT_NE(error_of(d).find("duplicate id"), std::string::npos) << error_of(d);

  d = full_scene();
  d["items"][5]["shape"] = "torus";
  EXPECT_NE(error_of(d).find("torus"), std::string::npos) << error_of(d);

  d = full_scene();
  d["items"][0]["kind"] = "wall";
  EXPECT_NE(error_of(d).find("\"wall\""), std::string::npos) << error_of(d);

  EXPECT_NE(error_of(json::parse(R"({"version":2,"items":[]})")).find("version"), std::string::npos);
  EXPECT_NE(error_of(json::parse(R"({"version":1,"items":[],"extra":1})")).find("extra"), std::string::npos);
  EXPECT_NE(error_of(json::array()).find("expected an object"), std::string::npos);
}

// Keep-out cylinders and meshes (obstacles for the collision layer, no motion fixture).
TEST(Scene, CylindersAndMeshesRoundTripAndBadOnesAreNamed) {
  const json doc = json::parse(R"({"version":1,"items":[
    {"id":"c1","kind":"keep_out_cylinder","center_mm":[100,0,50],"axis":[0,0,2],"radius_mm":20,"length_mm":200},
    {"id":"c2","kind":"keep_out_cylinder","center_mm":[0,100,50],"radius_mm":5,"length_mm":10},
    {"id":"m1","kind":"keep_out_mesh","vertices_mm":[[0,0,0],[10,0,0],[0,10,0],[0,0,10]],"triangles":[[0,1,2],[0,1,3],[1,2,3]]}
  ]})");
  const Scene s = Scene::from_json(doc);
  ASSERT_EQ(s.items().size(), 3u);
  EXPECT_TRUE(s.items()[0].collision_only());
  EXPECT_TRUE(s.fixtures(true).empty()) << "no motion fixture from them";
  const json again = s.to_json();
  EXPECT_EQ(Scene::from_json(again).to_json(), again);
  EXPECT_DOUBLE_EQ(again["items"][0]["axis"][2].get<double>(), 1.0) << "the axis is stored normalised";
  EXPECT_EQ(again["items"][1]["axis"], json::array({0.0, 0.0, 1.0})) << "the default axis";
  EXPECT_EQ(again["items"][2]["triangles"].size(), 3u);

  const auto bad = [&](const char* item) {
    json d = {{"version", 1}, {"items", json::array({json::parse(item)})}};
    return error_of(d);
  };
  EXPECT_NE(bad(R"({"kind":"keep_out_cylinder","center_mm":[0,0,0],"axis":[0,0,0],"radius_mm":1,"length_mm":1})").find("axis"), std::string::npos);
  EXPECT_NE(bad(R"({"kind":"keep_out_cylinder","center_mm":[0,0,0],"radius_mm":0,"length_mm":1})").find("radius_mm"), std::string::npos);
  EXPECT_NE(bad(R"({"kind":"keep_out_cylinder","center_mm":[0,0,0],"radius_mm":1})").find("length_mm"), std::string::npos);
  EXPECT_NE(bad(R"({"kind":"keep_out_mesh","vertices_mm":[[0,0,0],[1,0,0]],"triangles":[[0,1,1]]})").find("\"vertices_mm\": expected an array of 3.."),
            std::string::npos);
  EXPECT_NE(bad(R"({"kind":"keep_out_mesh","vertices_mm":[[0,0,0],[1,0,0],[0,"y",0]],"triangles":[[0,1,2]]})").find("\"vertices_mm\"[2]"),
            std::string::npos);
  EXPECT_NE(bad(R"({"kind":"keep_out_mesh","vertices_mm":[[0,0,0],[1,0,0],[0,1,1e9]],"triangles":[[0,1,2]]})").find("outside"), std::string::npos);
  EXPECT_NE(bad(R"({"kind":"keep_out_mesh","vertices_mm":[[0,0,0],[1,0,0],[0,1,0]],"triangles":[]})").find("\"triangles\": expected an array of 1.."),
            std::string::npos);
  EXPECT_NE(bad(R"({"kind":"keep_out_mesh","vertices_mm":[[0,0,0],[1,0,0],[0,1,0]],"triangles":[[0,1,2.5]]})").find("\"triangles\"[0]"),
            std::string::npos);
  EXPECT_NE(bad(R"({"kind":"keep_out_mesh","vertices_mm":[[0,0,0],[1,0,0],[0,1,0]],"triangles":[[0,1,1]]})").find("three different vertices"),
            std::string::npos);
  EXPECT_NE(bad(R"({"kind":"keep_out_mesh","vertices_mm":[[0,0,0],[1,0,0],[0,1,0]]})").find("triangles"), std::string::npos);

  // All the scene's meshes together stay within the bound: a second large mesh is refused.
  json big = {{"kind", "keep_out_mesh"}, {"vertices_mm", json::array()}, {"triangles", json::array()}};
  for (int i = 0; i < 12000; ++i) big["vertices_mm"].push_back({i * 0.01, (i % 7) * 1.0, (i % 3) * 1.0});
  for (int i = 0; i + 2 < 12000; ++i) big["triangles"].push_back({i, i + 1, i + 2});
  Scene t;
  t.add(Scene::item_from_json(big, "big"));
  try {
    t.add(Scene::item_from_json(big, "big2"));
    ADD_FAILURE() << "a second 12 000-vertex mesh was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("20000 triangles"), std::string::npos) << e.what();
  }
  EXPECT_EQ(t.items().size(), 1u) << "nothing was added";
}

TEST(Scene, NonFiniteNumbersAreRefused) {
  json d = full_scene();
  d["items"][0]["radius_mm"] = std::numeric_limits<double>::infinity();  // dumps as null
  EXPECT_FALSE(error_of(d).empty());
}

TEST(Scene, EditsAssignIdsAndRefuseUnknownOnes) {
  Scene s;
  const auto item = Scene::item_from_json(json::parse(R"({"kind":"keep_out_sphere","center_mm":[0,0,0],"radius_mm":5})"), "item");
  const std::string a = s.add(item), b = s.add(item);
  EXPECT_NE(a, b);
  EXPECT_THROW(s.add(*s.find(a)), std::invalid_argument);
  s.update(a, Scene::item_from_json(json::parse(R"({"kind":"keep_out_box","min_mm":[0,0,0],"max_mm":[1,1,1]})"), "item"));
  EXPECT_EQ(s.find(a)->kind, SceneItemKind::keep_out_box);
  EXPECT_EQ(s.find(a)->id, a);
  EXPECT_THROW(s.update("nope", item), std::out_of_range);
  s.remove(b);
  EXPECT_EQ(s.find(b), nullptr);
  EXPECT_THROW(s.remove(b), std::out_of_range);
}

TEST(Scene, KeepOutsAlwaysApplyPlanesOnlyWhenConstrained) {
  const Scene s = Scene::from_json(full_scene());
  EXPECT_EQ(s.fixtures(false).size(), 3u);  // sphere, box, keep-in
  EXPECT_EQ(s.fixtures(true).size(), 5u);   // + plane, line; objects are never fixtures
}
