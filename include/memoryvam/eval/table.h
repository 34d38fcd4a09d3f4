#pragma once
// A small result table that renders as Markdown, CSV and JSON (every table the eval area produces is one).
//
//   mvam::eval::Table t;
//   t.title = "Table 1: success rate (%)";
//   t.columns = {"variant", "backbone", "bowl→plate", "Avg."};
//   t.rows.push_back({Cell::text("full"), Cell::text("unet"), Cell::number(45.0, 1), Cell::missing()});
//   mvam::eval::write_table(t, out_dir, "table1");   // table1.md, table1.csv, table1.json (atomic writes)
//
// A Cell keeps both the display text (Markdown, CSV) and the exact number (JSON), so reports read back the values
// rather than re-parsing formatted strings. A missing value renders as "—" in Markdown, empty in CSV, null in JSON.
#include <optional>
#include <string>
#include <vector>

namespace mvam::eval {

/// One table cell: a text label, a number with its display precision, or missing.
struct Cell {
  std::string display;
  std::optional<double> value;
  bool is_missing = false;

  static Cell text(std::string s);
  /// `precision` digits after the decimal point in the display text.
  static Cell number(double v, int precision = 1);
  static Cell integer(long long v);
  static Cell missing();
};

struct Table {
  std::string title;
  std::vector<std::string> columns;
  std::vector<std::vector<Cell>> rows;
  /// Free-text lines printed under the table (how it was computed, what is missing).
  std::vector<std::string> notes;

  /// Throws mvam::Error unless every row has columns.size() cells.
  void validate() const;
};

/// "### title", a pipe table, then the notes as an italic paragraph.
std::string to_markdown(const Table& table);
/// Header row then one line per row (RFC 4180 quoting where needed). Notes and title are not included.
std::string to_csv(const Table& table);
/// {"title", "columns", "rows": [[...]], "notes"}; numbers as numbers, labels as strings, missing as null.
/// Each cell is written as {"display": ..., "value": ...} so the file reads back exactly.
std::string to_json(const Table& table);
/// Inverse of to_json; `origin` names the source in errors.
Table table_from_json(const std::string& text, const std::string& origin);

/// Writes <dir>/<stem>.md, .csv and .json atomically (the folder must exist).
void write_table(const Table& table, const std::string& dir, const std::string& stem);
/// Reads <path> written by write_table's .json output.
Table read_table_json(const std::string& path);

/// Quotes a CSV field when it holds a comma, a quote or a newline.
std::string csv_escape(const std::string& field);
/// Splits one CSV line (RFC 4180 quoting, no embedded newlines).
std::vector<std::string> parse_csv_line(const std::string& line);

}  // namespace mvam::eval
