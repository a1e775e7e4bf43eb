#include "gyrofuse/link/xtce.hpp"

#include <fmt/format.h>

#include <iterator>
#include <set>
#include <stdexcept>

#include "gyrofuse/base/markup.hpp"
#include "packet_layout.hpp"

namespace gyrofuse::link {

namespace {

using detail::FieldDescriber;
using Entry = FieldDescriber::Entry;
using Encoding = FieldDescriber::Encoding;
using detail::Dim;

/// One packet container: its name, which prefixes its parameters' names (XTCE names are unique
/// in a SpaceSystem), and its fields in wire order.
struct Packet {
  const char* name;
  std::vector<Entry> fields;
};

/// The primary header's bit fields (CCSDS 133.0-B-2 sec. 4.1.3), which the byte-wise layout
/// reads as three 16-bit words and unpacks; fixed by the standard, not by gyrofuse.
struct BitField {
  const char* name;
  unsigned bits;
  const char* description;
};
constexpr BitField kPrimaryHeader[] = {
    {"version", 3, "packet version number (0)"},
    {"type", 1, "packet type (0: telemetry)"},
    {"secondary_header_flag", 1, "1: the CUC time secondary header follows"},
    {"apid", 11, "application process identifier: 256 (0x100) science, 257 (0x101) housekeeping"},
    {"sequence_flags", 2, "3: unsegmented"},
    {"sequence_count", 14, "packets of this APID, modulo 16384"},
    {"packet_data_length", 16, "octets in the packet data field - 1"}};
constexpr unsigned primary_header_bits() {
  unsigned sum = 0;
  for (const BitField& f : kPrimaryHeader) sum += f.bits;
  return sum;
}
static_assert(primary_header_bits() == 8 * kPrimaryHeaderBytes);

Packet packet_header() {
  Packet p{"ccsds", {}};
  for (const BitField& f : kPrimaryHeader) p.fields.push_back({{f.name, "", f.description}, Encoding::kUnsigned, f.bits, {}, {}});
  FieldDescriber d;
  detail::TimeCode time;
  detail::time_code_layout(d, time);
  p.fields.insert(p.fields.end(), d.entries().begin(), d.entries().end());
  return p;
}

/// A packet's user data as its layout describes it, then the packet error control.
template <typename Frame, typename Layout>
Packet user_packet(const char* name, Layout layout) {
  FieldDescriber d;
  Frame frame;
  layout(d, frame);
  Packet p{name, d.entries()};
  p.fields.push_back({{"packet_error_control", "",
                       "CRC-16/IBM-3740 (poly 0x1021, init 0xFFFF) over the primary header through the end of the user "
                       "data; XTCE does not check it"},
                      Encoding::kUnsigned, 16, {}, {}});
  return p;
}

std::string parameter_name(const Packet& p, std::string_view field) { return fmt::format("{}_{}", p.name, field); }

/// Every array length and condition names an earlier scalar field of its packet, and no name
/// repeats: the layouts' references, checked where they become XTCE references.
void check_references(const Packet& p) {
  std::set<std::string> scalars, names;
  auto require_earlier = [&](const char* field, const char* user) {
    if (!scalars.count(field))
      throw std::logic_error(fmt::format("xtce: {}.{} refers to {}, which is not an earlier field", p.name, user, field));
  };
  for (const Entry& e : p.fields) {
    for (const Dim& d : e.dims)
      if (d.by) require_earlier(d.by, e.field.name);
    for (const detail::Condition& c : e.conditions) require_earlier(c.field, e.field.name);
    if (!names.insert(e.field.name).second) throw std::logic_error(fmt::format("xtce: {}.{} appears twice", p.name, e.field.name));
    if (e.dims.size() == 0) scalars.insert(e.field.name);
  }
}

std::string integer_encoding(const Entry& e) {
  const std::string attributes = fmt::format("sizeInBits=\"{}\" encoding=\"{}\" byteOrder=\"mostSignificantByteFirst\"", e.bits,
                                             e.encoding == Encoding::kSigned ? "twosComplement" : "unsigned");
  if (e.field.scale == 0.0) return fmt::format("<xtce:IntegerDataEncoding {}/>", attributes);
  return fmt::format(
      "<xtce:IntegerDataEncoding {}>\n          <xtce:DefaultCalibrator>\n            <xtce:PolynomialCalibrator>"
      "<xtce:Term coefficient=\"{}\" exponent=\"1\"/></xtce:PolynomialCalibrator>\n          </xtce:DefaultCalibrator>\n"
      "        </xtce:IntegerDataEncoding>",
      attributes, e.field.scale);
}

std::string encoding(const Entry& e) {
  switch (e.encoding) {
    case Encoding::kFloat:
      return fmt::format("<xtce:FloatDataEncoding sizeInBits=\"{}\" encoding=\"IEEE754_1985\" byteOrder=\"mostSignificantByteFirst\"/>", e.bits);
    case Encoding::kText:
      return fmt::format(
          "<xtce:StringDataEncoding encoding=\"UTF-8\">\n          <xtce:SizeInBits>\n            <xtce:Fixed><xtce:FixedValue>{}"
          "</xtce:FixedValue></xtce:Fixed>\n            <xtce:TerminationChar>00</xtce:TerminationChar>\n"
          "          </xtce:SizeInBits>\n        </xtce:StringDataEncoding>",
          e.bits);
    default: return integer_encoding(e);
  }
}

/// The type of one value: integers stay integers unless calibrated; a calibrated integer is a
/// float type with an integer encoding, as XTCE has it.
std::string scalar_type(const std::string& name, const Entry& e) {
  std::string element, attributes;
  if (e.encoding == Encoding::kText) element = "StringParameterType";
  else if (e.encoding == Encoding::kFloat) element = "FloatParameterType", attributes = " sizeInBits=\"32\"";
  else if (e.field.scale != 0.0) element = "FloatParameterType", attributes = " sizeInBits=\"64\"";
  else element = "IntegerParameterType", attributes = fmt::format(" signed=\"{}\" sizeInBits=\"{}\"", e.encoding == Encoding::kSigned, e.bits);
  const std::string units = *e.field.unit ? fmt::format("        <xtce:UnitSet><xtce:Unit>{}</xtce:Unit></xtce:UnitSet>\n", markup_escape(e.field.unit)) : "";
  return fmt::format("      <xtce:{0} name=\"{1}\"{2}>\n{3}        {4}\n      </xtce:{0}>\n", element, name, attributes, units, encoding(e));
}

std::string index_value(const Packet& p, const Dim& d) {
  if (!d.by) return fmt::format("<xtce:FixedValue>{}</xtce:FixedValue>", d.count - 1);
  return fmt::format("<xtce:DynamicValue><xtce:ParameterInstanceRef parameterRef=\"{}\"/><xtce:LinearAdjustment intercept=\"-1\"/></xtce:DynamicValue>",
                     parameter_name(p, d.by));
}

/// An array: its element type, then the array type with one Dimension per index, outermost
/// first, each from 0 to its length - 1 (a fixed length, or an earlier field's value).
std::string array_type(const Packet& p, const std::string& name, const Entry& e) {
  std::string out = scalar_type(name + "_element", e);
  fmt::format_to(std::back_inserter(out), "      <xtce:ArrayParameterType name=\"{}\" arrayTypeRef=\"{}_element\">\n        <xtce:DimensionList>\n",
                 name, name);
  for (const Dim& d : e.dims)
    fmt::format_to(std::back_inserter(out),
                   "          <xtce:Dimension>\n            <xtce:StartingIndex><xtce:FixedValue>0</xtce:FixedValue></xtce:StartingIndex>\n"
                   "            <xtce:EndingIndex>{}</xtce:EndingIndex>\n          </xtce:Dimension>\n",
                   index_value(p, d));
  return out + "        </xtce:DimensionList>\n      </xtce:ArrayParameterType>\n";
}

std::string comparison(const Packet& p, const detail::Condition& c) {
  return fmt::format("<xtce:Comparison parameterRef=\"{}\" value=\"{}\" comparisonOperator=\"{}\"/>", parameter_name(p, c.field), c.value,
                     c.compare == detail::Compare::kEquals ? "==" : "&gt;=");
}

/// An entry of a container: arrays as ArrayParameterRefEntry (their type gives the dimensions),
/// scalars as ParameterRefEntry; a field of a `when` block carries its IncludeCondition.
std::string entry(const Packet& p, const Entry& e) {
  const std::string name = parameter_name(p, e.field.name);
  const char* element = e.dims.empty() ? "ParameterRefEntry" : "ArrayParameterRefEntry";
  if (e.conditions.empty()) return fmt::format("          <xtce:{} parameterRef=\"{}\"/>\n", element, name);
  std::string test;
  for (const detail::Condition& c : e.conditions) test += comparison(p, c);
  if (e.conditions.size() > 1) test = "<xtce:ComparisonList>" + test + "</xtce:ComparisonList>";
  return fmt::format("          <xtce:{0} parameterRef=\"{1}\">\n            <xtce:IncludeCondition>{2}</xtce:IncludeCondition>\n"
                     "          </xtce:{0}>\n",
                     element, name, test);
}

std::string container(const Packet& p, const Packet* base, unsigned apid) {
  std::string out = fmt::format("      <xtce:SequenceContainer name=\"{}\"{}>\n        <xtce:EntryList>\n", p.name, base ? "" : " abstract=\"true\"");
  for (const Entry& e : p.fields) out += entry(p, e);
  out += "        </xtce:EntryList>\n";
  if (base)
    fmt::format_to(std::back_inserter(out),
                   "        <xtce:BaseContainer containerRef=\"{}\">\n          <xtce:RestrictionCriteria><xtce:Comparison "
                   "parameterRef=\"{}\" value=\"{}\" comparisonOperator=\"==\"/></xtce:RestrictionCriteria>\n        </xtce:BaseContainer>\n",
                   base->name, parameter_name(*base, "apid"), apid);
  return out + "      </xtce:SequenceContainer>\n";
}

constexpr const char* kDescription =
    "The gyrofuse board protocol v1 (docs/protocol.md). Each packet on the link follows the attached sync marker 1A CF FC 1D, "
    "which lies outside the packet and so outside XTCE's packet model: a receiver finds the marker first. The CCSDS packet "
    "ends with a CRC-16/IBM-3740 packet error control, described as a field but not checked by XTCE. All fields are "
    "big-endian. Sample times are derived, not fields: sample j (0..M-1) of a science packet was taken at "
    "ccsds_time_seconds + ccsds_time_fraction - (M - 1 - j) * science_period_us * 1e-6 s, and the fused rate belongs to the "
    "last sample. The rate of a raw count is science_raw_counts times science_lsb_dps of the same packet (deg/s): the scale "
    "is itself a field, so the counts stay raw here; in Yamcs apply it with an algorithm or in the client. Arrays list "
    "their outermost dimension first; the last index varies fastest.";

}  // namespace

std::string xtce_document(std::string_view tool_version) {
  const Packet header = packet_header();
  const Packet science = user_packet<ScienceFrame>("science", [](auto& io, auto& f) { detail::science_layout(io, f); });
  const Packet housekeeping = user_packet<Housekeeping>("housekeeping", [](auto& io, auto& h) { detail::housekeeping_layout(io, h); });
  const Packet* packets[] = {&header, &science, &housekeeping};
  std::string types, parameters;
  for (const Packet* p : packets) {
    check_references(*p);
    for (const Entry& e : p->fields) {
      const std::string name = parameter_name(*p, e.field.name);
      types += e.dims.empty() ? scalar_type(name + "_type", e) : array_type(*p, name + "_type", e);
      fmt::format_to(std::back_inserter(parameters),
                     "      <xtce:Parameter name=\"{0}\" parameterTypeRef=\"{0}_type\">\n        <xtce:LongDescription>{1}</xtce:LongDescription>\n"
                     "      </xtce:Parameter>\n",
                     name, markup_escape(e.field.description));
    }
  }
  return fmt::format(
      "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n"
      "<xtce:SpaceSystem xmlns:xtce=\"http://www.omg.org/spec/XTCE/20180204\" name=\"gyrofuse\">\n"
      "  <xtce:LongDescription>{}</xtce:LongDescription>\n"
      "  <xtce:Header validationStatus=\"Released\" version=\"{}\"/>\n  <xtce:TelemetryMetaData>\n"
      "    <xtce:ParameterTypeSet>\n{}    </xtce:ParameterTypeSet>\n    <xtce:ParameterSet>\n{}    </xtce:ParameterSet>\n"
      "    <xtce:ContainerSet>\n{}{}{}    </xtce:ContainerSet>\n  </xtce:TelemetryMetaData>\n</xtce:SpaceSystem>\n",
      markup_escape(kDescription), markup_escape(tool_version), types, parameters, container(header, nullptr, 0),
      container(science, &header, kApidScience), container(housekeeping, &header, kApidHousekeeping));
}

}  // namespace gyrofuse::link
