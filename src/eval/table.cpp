#include "memoryvam/eval/table.h"

#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>

#include "memoryvam/core/atomic_file.h"
#include "memoryvam/core/error.h"

namespace mvam::eval {

using nlohmann::ordered_json;

Cell Cell::text(std::string s) {
  Cell c;
  c.display = std::move(s);
  return c;
}

Cell Cell::number(double v, int precision) {
  Cell c;
  if (!std::isfinite(v)) {
    // JSON has no inf/nan: keep the display, drop the value.
    c.display = std::isnan(v) ? "nan" : (v > 0 ? "inf" : "-inf");
    return c;
  }
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.*f", precision, v);
  c.display = buf;
  c.value = v;
  return c;
}

Cell Cell::integer(long long v) {
  Cell c;
  c.display = std::to_string(v);
  c.value = static_cast<double>(v);
  return c;
}

Cell Cell::missing() {
  Cell c;
  c.display = "—";
  c.is_missing = true;
  return c;
}

void Table::validate() const {
  for (size_t i = 0; i < rows.size(); ++i)
    if (rows[i].size() != columns.size())
      throw Error("table '" + title + "': row " + std::to_string(i) + " has " + std::to_string(rows[i].size()) +
                  " cells but there are " + std::to_string(columns.size()) + " columns");
}

namespace {
// Pipes inside a cell would break the Markdown table.
std::string md_cell(const std::string& s) {
  std::string out;
  for (char ch : s) {
    if (ch == '|') out += "\\|";
    else if (ch == '\n') out += ' ';
    else out += ch;
  }
  return out;
}
}  // namespace

std::string to_markdown(const Table& table) {
  table.validate();
  std::string out;
  if (!table.title.empty()) out += "### " + table.title + "\n\n";
  out += "|";
  for (const auto& c : table.columns) out += " " + md_cell(c) + " |";
  out += "\n|";
  for (size_t i = 0; i < table.columns.size(); ++i) out += i == 0 ? " --- |" : " ---: |";
  out += "\n";
  for (const auto& row : table.rows) {
    out += "|";
    for (const auto& cell : row) out += " " + md_cell(cell.display) + " |";
    out += "\n";
  }
  if (!table.notes.empty()) {
    out += "\n";
    for (const auto& n : table.notes) out += "_" + n + "_  \n";
  }
  return out;
}

std::string csv_escape(const std::string& field) {
  if (field.find_first_of(",\"\n\r") == std::string::npos) return field;
  std::string out = "\"";
  for (char ch : field) {
    if (ch == '"') out += "\"\"";
    else out += ch;
  }
  return out + "\"";
}

std::vector<std::string> parse_csv_line(const std::string& line) {
  std::vector<std::string> fields;
  std::string cur;
  bool quoted = false;
  for (size_t i = 0; i < line.size(); ++i) {
    const char ch = line[i];
    if (quoted) {
      if (ch == '"' && i + 1 < line.size() && line[i + 1] == '"') {
        cur += '"';
        ++i;
      } else if (ch == '"') {
        quoted = false;
      } else {
        cur += ch;
      }
    } else if (ch == '"') {
      quoted = true;
    } else if (ch == ',') {
      fields.push_back(cur);
      cur.clear();
    } else if (ch != '\r') {
      cur += ch;
    }
  }
  fields.push_back(cur);
  return fields;
}

std::string to_csv(const Table& table) {
  table.validate();
  std::string out;
  for (size_t i = 0; i < table.columns.size(); ++i) out += (i ? "," : "") + csv_escape(table.columns[i]);
  out += "\n";
  for (const auto& row : table.rows) {
    for (size_t i = 0; i < row.size(); ++i) {
      // CSV carries the full-precision number when there is one, so spreadsheets see exact values.
      std::string f;
      if (row[i].is_missing) f = "";
      else if (row[i].value) {
        char buf[64];
        std::snprintf(buf, sizeof(buf), "%.10g", *row[i].value);
        f = buf;
      } else f = row[i].display;
      out += (i ? "," : "") + csv_escape(f);
    }
    out += "\n";
  }
  return out;
}

std::string to_json(const Table& table) {
  table.validate();
  ordered_json j;
  j["title"] = table.title;
  j["columns"] = table.columns;
  ordered_json rows = ordered_json::array();
  for (const auto& row : table.rows) {
    ordered_json r = ordered_json::array();
    for (const auto& cell : row) {
      ordered_json c;
      c["display"] = cell.display;
      c["value"] = cell.value ? ordered_json(*cell.value) : ordered_json(nullptr);
      if (cell.is_missing) c["missing"] = true;
      r.push_back(c);
    }
    rows.push_back(r);
  }
  j["rows"] = rows;
  j["notes"] = table.notes;
  return j.dump(2) + "\n";
}

Table table_from_json(const std::string& text, const std::string& origin) {
  try {
    const auto j = nlohmann::json::parse(text);
    Table t;
    t.title = j.at("title").get<std::string>();
    t.columns = j.at("columns").get<std::vector<std::string>>();
    for (const auto& r : j.at("rows")) {
      std::vector<Cell> row;
      for (const auto& c : r) {
        Cell cell;
        cell.display = c.at("display").get<std::string>();
        if (!c.at("value").is_null()) cell.value = c.at("value").get<double>();
        cell.is_missing = c.value("missing", false);
        row.push_back(cell);
      }
      t.rows.push_back(std::move(row));
    }
    if (j.contains("notes")) t.notes = j.at("notes").get<std::vector<std::string>>();
    t.validate();
    return t;
  } catch (const nlohmann::json::exception& e) {
    throw Error(origin + ": not a table JSON file (" + e.what() + ")");
  }
}

void write_table(const Table& table, const std::string& dir, const std::string& stem) {
  const std::string base = dir + "/" + stem;
  core::write_file_atomic(base + ".md", to_markdown(table));
  core::write_file_atomic(base + ".csv", to_csv(table));
  core::write_file_atomic(base + ".json", to_json(table));
}

Table read_table_json(const std::string& path) { return table_from_json(core::read_file(path), path); }

}  // namespace mvam::eval
