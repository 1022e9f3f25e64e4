// A streaming JSON writer for report.json: objects, arrays, escaped strings, round-trip numbers.
// Just enough for the report; nothing in solidfarm reads JSON.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace solidfarm {

class JsonWriter {
 public:
  JsonWriter& begin_object();
  JsonWriter& end_object();
  JsonWriter& begin_array();
  JsonWriter& end_array();
  /// The next member's name, inside an object.
  JsonWriter& key(std::string_view name);
  JsonWriter& value(std::string_view text);
  JsonWriter& value(const char* text) { return value(std::string_view(text)); }
  JsonWriter& value(double number);  ///< shortest round-trip form; null when not finite
  JsonWriter& value(long number);
  JsonWriter& value(int number) { return value(static_cast<long>(number)); }
  JsonWriter& value(std::size_t number);
  JsonWriter& value(bool flag);
  template <class T>
  JsonWriter& member(std::string_view name, const T& v) {
    return key(name).value(v);
  }

  /// The document, two-space indented.
  const std::string& text() const { return out_; }

 private:
  void separate();
  void open(char bracket);
  void close(char bracket);

  std::string out_;
  std::vector<bool> empty_;  ///< per open container: nothing written into it yet
  bool after_key_ = false;
};

}  // namespace solidfarm
