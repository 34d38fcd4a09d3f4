// The explicit task registry: one factory per folder src/sim/tasks/<name>/, in a fixed order.
#include <mutex>

#include "memoryvam/core/error.h"
#include "memoryvam/sim/task.h"
#include "task_instance.h"

namespace mvam::sim {

std::unique_ptr<TaskInstance> make_task_bowl_plate();
std::unique_ptr<TaskInstance> make_task_bottle_plate();
std::unique_ptr<TaskInstance> make_task_bowl_x3();
std::unique_ptr<TaskInstance> make_task_bottle_x3();
std::unique_ptr<TaskInstance> make_task_bowl_x5();
std::unique_ptr<TaskInstance> make_task_bowl_x7();
std::unique_ptr<TaskInstance> make_task_swap2();
std::unique_ptr<TaskInstance> make_task_rot3();
std::unique_ptr<TaskInstance> make_task_cheese_basket();
std::unique_ptr<TaskInstance> make_task_cheese_empty();
std::unique_ptr<TaskInstance> make_task_toy_pickup_x1();
std::unique_ptr<TaskInstance> make_task_toy_pickup_x3();
std::unique_ptr<TaskInstance> make_task_toy_pickup_x5();
std::unique_ptr<TaskInstance> make_task_place_return();
std::unique_ptr<TaskInstance> make_task_shell_game();

const std::vector<TaskEntry>& task_factories() {
  static const std::vector<TaskEntry> entries = {
      {"bowl_plate", make_task_bowl_plate},       {"bottle_plate", make_task_bottle_plate},
      {"bowl_x3", make_task_bowl_x3},             {"bottle_x3", make_task_bottle_x3},
      {"bowl_x5", make_task_bowl_x5},             {"bowl_x7", make_task_bowl_x7},
      {"swap2", make_task_swap2},                 {"rot3", make_task_rot3},
      {"cheese_basket", make_task_cheese_basket}, {"cheese_empty", make_task_cheese_empty},
      {"toy_pickup_x1", make_task_toy_pickup_x1}, {"toy_pickup_x3", make_task_toy_pickup_x3},
      {"toy_pickup_x5", make_task_toy_pickup_x5}, {"place_return", make_task_place_return},
      {"shell_game", make_task_shell_game},
  };
  return entries;
}

std::vector<std::string> task_names() {
  std::vector<std::string> out;
  for (const auto& e : task_factories()) out.push_back(e.name);
  return out;
}

std::unique_ptr<TaskInstance> make_task_instance(const std::string& name) {
  for (const auto& e : task_factories())
    if (e.name == name) return e.make();
  std::string all;
  for (const auto& n : task_names()) all += (all.empty() ? "" : ", ") + n;
  throw Error("unknown task '" + name + "'; valid tasks: " + all + " (see `memoryvam tasks`)");
}

const std::vector<TaskSpec>& task_registry() {
  static const std::vector<TaskSpec> specs = [] {
    std::vector<TaskSpec> out;
    for (const auto& e : task_factories()) out.push_back(e.make()->spec);
    return out;
  }();
  return specs;
}

const TaskSpec& find_task(const std::string& name) {
  for (const auto& s : task_registry())
    if (s.name == name) return s;
  make_task_instance(name);  // throws the error listing valid names
  throw Error("unknown task '" + name + "'");
}

}  // namespace mvam::sim
