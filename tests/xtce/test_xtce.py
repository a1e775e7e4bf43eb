"""The XTCE export (`gyrofuse xtce`) read by an XTCE interpreter written here from the standard
alone (OMG XTCE 1.2, CCSDS 660.0-B-2) and sharing no code with gyrofuse: it checks the document's
structure against XTCE 1.2's content models, then decodes captured packets with nothing but the
document and compares every value with what `gyrofuse decode` reads from the same archive.

Framing is not XTCE's: the attached sync marker, the packet length and the CRC are handled here
by hand, as a ground station's frame layer would, and the document says so."""
import binascii
import csv
import json
import math
import os
import pathlib
import re
import struct
import subprocess
import xml.etree.ElementTree as ET

import pytest

EXE = os.environ["GYROFUSE_EXE"]
SOURCE = pathlib.Path(os.environ["GYROFUSE_SOURCE_DIR"])
NS = "http://www.omg.org/spec/XTCE/20180204"
SYNC = bytes.fromhex("1ACFFC1D")
UNBOUNDED = math.inf


def cli(*args, check=True):
    r = subprocess.run([EXE, *map(str, args)], capture_output=True, text=True)
    if check:
        assert r.returncode == 0, r.stdout + r.stderr
    return r


def local(element):
    assert element.tag.startswith("{" + NS + "}"), f"{element.tag} is outside the XTCE 1.2 namespace"
    return element.tag[len(NS) + 2:]


def x(name):
    return f"{{{NS}}}{name}"


# --- Structure: the content models of XTCE 1.2 (SpaceSystem.xsd) for the elements gyrofuse uses.
# Each model is a sequence of particles (allowed names, min, max); a choice is one particle with
# several names. Elements XTCE allows but gyrofuse does not write are left out, so a child that is
# not listed fails the test as surely as one out of order.
NAME_DESCRIPTION = [(("LongDescription",), 0, 1), (("AliasSet",), 0, 1), (("AncillaryDataSet",), 0, 1)]
ENCODINGS = ("IntegerDataEncoding", "FloatDataEncoding", "StringDataEncoding", "BinaryDataEncoding")
INTEGER_VALUE = [(("FixedValue", "DynamicValue", "DiscreteLookupList"), 1, 1)]
MATCH_CRITERIA = [(("Comparison", "ComparisonList", "BooleanExpression", "CustomAlgorithm"), 1, 1)]
SEQUENCE_ENTRY = [(("LocationInContainerInBits",), 0, 1), (("RepeatEntry",), 0, 1), (("IncludeCondition",), 0, 1),
                  (("TimeAssociation",), 0, 1), (("AncillaryDataSet",), 0, 1)]
CONTENT = {
    "SpaceSystem": NAME_DESCRIPTION + [(("Header",), 0, 1), (("TelemetryMetaData",), 0, 1), (("CommandMetaData",), 0, 1)],
    "Header": [],
    "TelemetryMetaData": [(("ParameterTypeSet",), 0, 1), (("ParameterSet",), 0, 1), (("ContainerSet",), 0, 1)],
    "ParameterTypeSet": [(("IntegerParameterType", "FloatParameterType", "StringParameterType", "ArrayParameterType"), 1, UNBOUNDED)],
    "IntegerParameterType": NAME_DESCRIPTION + [(("UnitSet",), 0, 1), (ENCODINGS, 0, 1)],
    "FloatParameterType": NAME_DESCRIPTION + [(("UnitSet",), 0, 1), (ENCODINGS, 0, 1)],
    "StringParameterType": NAME_DESCRIPTION + [(("UnitSet",), 0, 1), (ENCODINGS, 0, 1)],
    "ArrayParameterType": NAME_DESCRIPTION + [(("DimensionList",), 1, 1)],
    "UnitSet": [(("Unit",), 0, UNBOUNDED)],
    "IntegerDataEncoding": [(("ErrorDetectCorrect",), 0, 1), (("DefaultCalibrator",), 0, 1), (("ContextCalibratorList",), 0, 1)],
    "FloatDataEncoding": [(("ErrorDetectCorrect",), 0, 1), (("DefaultCalibrator",), 0, 1), (("ContextCalibratorList",), 0, 1)],
    "DefaultCalibrator": [(("AncillaryDataSet",), 0, 1), (("SplineCalibrator", "PolynomialCalibrator", "MathOperationCalibrator"), 1, 1)],
    "PolynomialCalibrator": [(("Term",), 1, UNBOUNDED)],
    "StringDataEncoding": [(("ErrorDetectCorrect",), 0, 1), (("SizeInBits", "Variable"), 1, 1)],
    "SizeInBits": [(("Fixed",), 1, 1), (("TerminationChar",), 0, 1), (("LeadingSize",), 0, 1)],
    "Fixed": [(("FixedValue",), 1, 1)],
    "DimensionList": [(("Dimension",), 1, UNBOUNDED)],
    "Dimension": [(("StartingIndex",), 1, 1), (("EndingIndex",), 1, 1)],
    "StartingIndex": INTEGER_VALUE,
    "EndingIndex": INTEGER_VALUE,
    "DynamicValue": [(("ParameterInstanceRef",), 1, 1), (("LinearAdjustment",), 0, 1)],
    "ParameterSet": [(("Parameter", "ParameterRef"), 1, UNBOUNDED)],
    "Parameter": NAME_DESCRIPTION + [(("ParameterProperties",), 0, 1)],
    "ContainerSet": [(("SequenceContainer",), 1, UNBOUNDED)],
    "SequenceContainer": NAME_DESCRIPTION + [(("DefaultRateInStream",), 0, 1), (("RateInStreamSet",), 0, 1), (("BinaryEncoding",), 0, 1),
                                             (("EntryList",), 1, 1), (("BaseContainer",), 0, 1)],
    "EntryList": [(("ParameterRefEntry", "ArrayParameterRefEntry", "ContainerRefEntry"), 0, UNBOUNDED)],
    "ParameterRefEntry": SEQUENCE_ENTRY,
    "ArrayParameterRefEntry": SEQUENCE_ENTRY + [(("DimensionList",), 0, 1)],
    "IncludeCondition": MATCH_CRITERIA,
    "BaseContainer": [(("RestrictionCriteria",), 0, 1)],
    "RestrictionCriteria": MATCH_CRITERIA,
    "ComparisonList": [(("Comparison",), 1, UNBOUNDED)],
    "Comparison": [], "ParameterInstanceRef": [], "LinearAdjustment": [], "Term": [],
}
TEXT_ONLY = {"LongDescription", "Unit", "FixedValue", "TerminationChar"}
REQUIRED = {
    "SpaceSystem": ["name"], "Header": ["validationStatus"], "Parameter": ["name", "parameterTypeRef"],
    "ArrayParameterType": ["name", "arrayTypeRef"], "IntegerParameterType": ["name"], "FloatParameterType": ["name"],
    "StringParameterType": ["name"], "SequenceContainer": ["name"], "ParameterRefEntry": ["parameterRef"],
    "ArrayParameterRefEntry": ["parameterRef"], "BaseContainer": ["containerRef"], "Comparison": ["parameterRef", "value"],
    "ParameterInstanceRef": ["parameterRef"], "Term": ["coefficient", "exponent"],
}
ENUMERATIONS = {  # (element, attribute): the values XTCE 1.2 allows
    ("Header", "validationStatus"): {"Unknown", "Working", "Draft", "Test", "Validated", "Released", "Withdrawn"},
    ("Comparison", "comparisonOperator"): {"==", "!=", "<", "<=", ">", ">="},
    ("IntegerDataEncoding", "encoding"): {"unsigned", "signMagnitude", "twosComplement", "onesComplement", "BCD", "packedBCD"},
    ("FloatDataEncoding", "encoding"): {"IEEE754_1985", "IEEE754", "MILSTD_1750A", "DEC", "IBM", "TI"},
    ("FloatDataEncoding", "sizeInBits"): {"16", "32", "40", "48", "64", "80", "128"},
    ("FloatParameterType", "sizeInBits"): {"32", "64", "128"},
    ("StringDataEncoding", "encoding"): {"US-ASCII", "ISO-8859-1", "Windows-1252", "UTF-8", "UTF-16", "UTF-16LE", "UTF-16BE"},
    ("IntegerParameterType", "signed"): {"true", "false"},
    ("SequenceContainer", "abstract"): {"true", "false"},
}
NAME_TYPE = re.compile(r"[^./:\[\] ]+")  # XTCE NameType: no path or index characters


def check_content(element):
    """The element's children follow its content model; returns the problems found."""
    name = local(element)
    children = [local(c) for c in element]
    if name in TEXT_ONLY:
        return [f"{name} has children {children}"] if children else []
    if name not in CONTENT:
        return [f"{name} is not an element gyrofuse's XTCE subset knows"]
    problems, k = [], 0
    for names, lo, hi in CONTENT[name]:
        count = 0
        while k < len(children) and children[k] in names and count < hi:
            k, count = k + 1, count + 1
        if count < lo:
            problems.append(f"{name}: expected {'|'.join(names)} at child {k}, found {children[k:k + 1]}")
    if k < len(children):
        problems.append(f"{name}: child {children[k]} (position {k}) is out of place in {children}")
    return problems


def check_attributes(element):
    name, problems = local(element), []
    for a in REQUIRED.get(name, []):
        if a not in element.attrib:
            problems.append(f"{name} lacks {a}")
    for (owner, a), allowed in ENUMERATIONS.items():
        if owner == name and a in element.attrib and element.attrib[a] not in allowed:
            problems.append(f"{name} {a}={element.attrib[a]!r} is not one of {sorted(allowed)}")
    if "name" in element.attrib and not NAME_TYPE.fullmatch(element.attrib["name"]):
        problems.append(f"{name} name {element.attrib['name']!r} is not an XTCE NameType")
    return problems


# --- An XTCE interpreter for the constructs above: types, calibrators, arrays with dynamic
# dimensions, include conditions and container inheritance with restriction criteria.
class Bits:
    def __init__(self, data):
        self.value, self.size, self.pos = int.from_bytes(data, "big"), 8 * len(data), 0

    def take(self, n):
        end = self.pos + n
        assert end <= self.size, f"the container reads past the packet's {self.size} bits"
        self.pos = end
        return self.value >> (self.size - end) & ((1 << n) - 1)


class Xtce:
    def __init__(self, root):
        tm = root.find(x("TelemetryMetaData"))
        self.types = {t.get("name"): t for t in tm.find(x("ParameterTypeSet"))}
        self.parameters = {p.get("name"): p.get("parameterTypeRef") for p in tm.find(x("ParameterSet"))}
        self.containers = {c.get("name"): c for c in tm.find(x("ContainerSet"))}

    def children_of(self, container_name):
        for c in self.containers.values():
            base = c.find(x("BaseContainer"))
            if base is not None and base.get("containerRef") == container_name:
                yield c, base.find(x("RestrictionCriteria"))

    def decode(self, packet):
        """The packet's values by parameter name, and the concrete container it matched."""
        roots = [c for c in self.containers.values() if c.find(x("BaseContainer")) is None]
        assert len(roots) == 1
        bits, values = Bits(packet), {}
        container = roots[0]
        while True:
            self.read_entries(container, bits, values)
            matches = [c for c, criteria in self.children_of(container.get("name")) if criteria is None or self.holds(criteria, values)]
            if not matches:
                break
            assert len(matches) == 1, [c.get("name") for c in matches]
            container = matches[0]
        assert bits.pos == 8 * len(packet), f"{container.get('name')} ends at bit {bits.pos} of {8 * len(packet)}"
        return container.get("name"), values

    def read_entries(self, container, bits, values):
        for entry in container.find(x("EntryList")):
            condition = entry.find(x("IncludeCondition"))
            if condition is not None and not self.holds(condition, values):
                continue
            name = entry.get("parameterRef")
            values[name] = self.read_value(self.types[self.parameters[name]], bits, values)

    def holds(self, criteria, values):
        (test,) = list(criteria)
        comparisons = list(test) if local(test) == "ComparisonList" else [test]
        return all(self.compare(c, values) for c in comparisons)

    @staticmethod
    def compare(c, values):
        left, right = values[c.get("parameterRef")], float(c.get("value"))
        op = c.get("comparisonOperator", "==")
        return {"==": left == right, "!=": left != right, "<": left < right, "<=": left <= right, ">": left > right, ">=": left >= right}[op]

    def read_value(self, ptype, bits, values):
        if local(ptype) == "ArrayParameterType":
            return self.read_array(ptype, bits, values)
        (encoding,) = [e for e in ptype if local(e) in ("IntegerDataEncoding", "FloatDataEncoding", "StringDataEncoding")]
        assert encoding.get("byteOrder", "mostSignificantByteFirst") == "mostSignificantByteFirst"
        kind = local(encoding)
        if kind == "StringDataEncoding":
            size = int(encoding.find(f"{x('SizeInBits')}/{x('Fixed')}/{x('FixedValue')}").text)
            raw = bits.take(size).to_bytes(size // 8, "big")
            end = encoding.find(f"{x('SizeInBits')}/{x('TerminationChar')}")
            return raw.split(bytes.fromhex(end.text))[0].decode("utf-8") if end is not None else raw.decode("utf-8")
        size = int(encoding.get("sizeInBits", "32" if kind == "FloatDataEncoding" else "8"))
        raw = bits.take(size)
        if kind == "FloatDataEncoding":
            assert size == 32 and encoding.get("encoding", "IEEE754_1985") == "IEEE754_1985"
            raw = struct.unpack(">f", raw.to_bytes(4, "big"))[0]
        elif encoding.get("encoding", "unsigned") == "twosComplement" and raw >> (size - 1):
            raw -= 1 << size
        calibrator = encoding.find(f"{x('DefaultCalibrator')}/{x('PolynomialCalibrator')}")
        if calibrator is None:
            return raw
        return sum(float(t.get("coefficient")) * raw ** int(t.get("exponent")) for t in calibrator)

    def read_array(self, ptype, bits, values):
        lengths = []
        for d in ptype.find(x("DimensionList")):
            start, end = (self.integer_value(d.find(x(k)), values) for k in ("StartingIndex", "EndingIndex"))
            lengths.append(end - start + 1)
        element = self.types[ptype.get("arrayTypeRef")]

        def nested(depth):
            return [nested(depth + 1) if depth + 1 < len(lengths) else self.read_value(element, bits, values) for _ in range(lengths[depth])]
        return nested(0)

    @staticmethod
    def integer_value(node, values):
        (v,) = list(node)
        if local(v) == "FixedValue":
            return int(v.text)
        ref = v.find(x("ParameterInstanceRef"))
        adjust = v.find(x("LinearAdjustment"))
        slope = float(adjust.get("slope", 1)) if adjust is not None else 1.0
        intercept = float(adjust.get("intercept", 0)) if adjust is not None else 0.0
        return int(round(values[ref.get("parameterRef")] * slope + intercept))


# --- The frame layer, outside XTCE: the raw archive's data records, sync markers, the packet
# length from the primary header and the CRC-16/IBM-3740 packet error control.
def archive_bytes(path):
    blob = path.read_bytes()
    assert blob.startswith(b"GYROFUSE-RAW-v1\n")
    pos, data = 16, bytearray()
    while pos + 28 <= len(blob):
        magic, kind, length = struct.unpack_from("<4sB3xI", blob, pos)
        assert magic == b"GFRC"
        end = pos + 28 + length + 4
        (crc,) = struct.unpack_from("<I", blob, end - 4)
        assert binascii.crc32(blob[pos:end - 4]) == crc, f"record at byte {pos}"
        if kind == 1:
            data += blob[pos + 28:end - 4]
        pos = end
    return bytes(data)


def packets(stream):
    """Every packet behind a sync marker whose CRC holds."""
    k = stream.find(SYNC)
    while k >= 0:
        start = k + len(SYNC)
        if start + 6 <= len(stream):
            length = 6 + struct.unpack_from(">H", stream, start + 4)[0] + 1
            packet = stream[start:start + length]
            if len(packet) == length and length > 8 and binascii.crc_hqx(packet[:-2], 0xFFFF) == struct.unpack(">H", packet[-2:])[0]:
                yield packet
                k = stream.find(SYNC, start + length)
                continue
        k = stream.find(SYNC, k + 1)


def flat(v):
    return [y for e in v for y in flat(e)] if isinstance(v, list) else [v]


def as_float32(v):
    return struct.unpack("<f", struct.pack("<f", v))[0]


@pytest.fixture(scope="module")
def document(tmp_path_factory):
    path = tmp_path_factory.mktemp("xtce") / "gyrofuse.xtce.xml"
    cli("xtce", "--out", path)
    return ET.parse(path).getroot()


def test_the_document_follows_xtce_1_2_content_models_and_every_reference_resolves(document):
    problems = []
    for element in document.iter():
        problems += check_content(element) + check_attributes(element)
    xtce = Xtce(document)
    names = list(xtce.types) + list(xtce.parameters) + list(xtce.containers)
    assert len(names) == len(set(names)), "a name is used twice"
    for element in document.iter():
        for attribute, targets in (("parameterTypeRef", xtce.types), ("arrayTypeRef", xtce.types),
                                   ("parameterRef", xtce.parameters), ("containerRef", xtce.containers)):
            if attribute in element.attrib and element.get(attribute) not in targets:
                problems.append(f"{local(element)} {attribute}={element.get(attribute)!r} resolves to nothing")
    assert not problems, "\n".join(problems)


def test_every_parameter_is_described_and_values_with_a_unit_say_it(document):
    xtce = Xtce(document)
    for name in xtce.parameters:
        p = document.find(f".//{x('Parameter')}[@name='{name}']")
        assert p.findtext(x("LongDescription")), f"{name} has no description"

    def unit(name):
        t = xtce.types[xtce.parameters[name]]
        if local(t) == "ArrayParameterType":
            t = xtce.types[t.get("arrayTypeRef")]
        return t.findtext(f"{x('UnitSet')}/{x('Unit')}")
    assert unit("science_fused_dps_x") == "deg/s"
    assert unit("science_period_us") == "us"
    assert unit("science_temperature_c") == "degC"
    assert unit("science_lsb_dps") == "deg/s"
    assert unit("housekeeping_uptime_s") == "s"
    assert unit("ccsds_time_fraction") == "s"


def decoded_by_xtce(document, capture):
    """(science samples as decode writes them, the last housekeeping packet's values)."""
    xtce = Xtce(document)
    rows, housekeeping, last_t, gyros = [], None, -math.inf, 0
    for packet in packets(archive_bytes(capture / "raw.gfa")):
        container, v = xtce.decode(packet)
        assert v["ccsds_packet_data_length"] == len(packet) - 7
        if container == "housekeeping":
            housekeeping = v
            continue
        assert container == "science"
        n, m = v["science_n_gyros"], v["science_m_samples"]
        gyros = gyros or n
        board_time = v["ccsds_time_seconds"] + v["ccsds_time_fraction"]
        for j in range(m):
            t = board_time - (m - 1 - j) * v["science_period_us"] * 1e-6
            if n != gyros or not t > last_t + 1e-9:
                continue  # decode's rule: a different layout, or a sample already seen
            last_t = t
            counts = v["science_raw_counts"][j]
            row = {"t_s": t}
            for i in range(n):
                for a, axis in enumerate("xyz"):
                    row[f"g{i + 1}_{axis}"] = counts[i][a] * v["science_lsb_dps"]
                    row[f"onboard_{axis}"] = v[f"science_fused_dps_{axis}"] if j == m - 1 else None
                row[f"temp_c_{i + 1}"] = v["science_temperature_c"][i]
            rows.append(row)
    return rows, housekeeping


def decoded_by_gyrofuse(capture, tmp):
    cli("decode", capture, "--csv", tmp / "decoded.csv", "--json", tmp / "decoded.json")
    with open(tmp / "decoded.csv") as f:
        rows = [{k: float(v) if v else None for k, v in r.items()} for r in csv.DictReader(f)]
    return rows, json.loads((tmp / "decoded.json").read_text())["housekeeping"]


def compare_science(ours, theirs):
    assert len(ours) == len(theirs) > 0
    for a, b in zip(ours, theirs):
        assert a.keys() == b.keys()
        for k in a:
            if a[k] is None or b[k] is None:
                assert a[k] is None and b[k] is None, k
            elif k.startswith("temp_c") or k == "t_s":
                # the calibrator multiplies by 0.01 where decode divides by 100, and the sample
                # time sums in another order: one rounding apart, far below a step of 1e-5
                assert a[k] == pytest.approx(b[k], rel=0, abs=1e-9), k
            else:
                assert a[k] == b[k], k  # the same float32 times the same count


def compare_housekeeping(ours, theirs):
    hk = {k[len("housekeeping_"):]: v for k, v in ours.items() if k.startswith("housekeeping_")}
    assert hk["flags"] & 1 == theirs["steady_state"] and bool(hk["flags"] & 2) == theirs["float32"]
    for k in ("version", "serial", "firmware", "gyro_part", "n_gyros", "method", "uptime_s"):
        assert hk[k] == theirs[k], k
    for k in ("dt_s", "rho_white", "rho_bias", "rate_ar_coeff", "q_rate_dps2", "p0_rate_dps2", "sigma_dps", "q_bias_dps2", "p0_bias_dps2"):
        assert flat(hk[k]) == [as_float32(y) for y in flat(theirs[k])], k
    assert ("rho_white_y" in hk) == ("axis_y" in theirs)
    for axis in ("y", "z"):
        if f"axis_{axis}" in theirs:
            for k, v in theirs[f"axis_{axis}"].items():
                assert flat(hk[f"{k}_{axis}"]) == [as_float32(y) for y in flat(v)], (axis, k)
    assert hk.get("mounting") == theirs.get("mounting")
    assert ("thermal_reference_c" in hk) == ("thermal" in theirs)
    if "thermal" in theirs:
        t = theirs["thermal"]
        assert hk["thermal_reference_c"] == as_float32(t["reference_c"])
        assert flat(hk["thermal_lag_s"]) == [as_float32(y) for y in t["lag_s"]]
        assert flat(hk["thermal_coeff"]) == [as_float32(y) for y in t["coeff"]]
    return hk


def test_the_golden_capture_decodes_through_the_document_alone_as_decode_reads_it(document, tmp_path):
    capture = SOURCE / "tests/golden/capture"
    rows, housekeeping = decoded_by_xtce(document, capture)
    expected_rows, expected_housekeeping = decoded_by_gyrofuse(capture, tmp_path)
    compare_science(rows, expected_rows)
    assert housekeeping is not None
    compare_housekeeping(housekeeping, expected_housekeeping)


def test_a_two_sided_board_with_thermal_compensation_decodes_through_the_document(document, tmp_path):
    # GIVEN the two-sided preset (chips mounted on both faces, a model per axis) at 100 Hz (the
    # emulator sends whole 1 s frames) announcing its thermal compensation: housekeeping v3
    # with every optional block of the layout
    spec = json.loads((SOURCE / "assets/presets/two-sided-array.json").read_text())
    spec["rate_hz"] = 100
    (tmp_path / "board.json").write_text(json.dumps(spec))
    link, capture = tmp_path / "tty", tmp_path / "capture"
    board = subprocess.Popen([EXE, "emulate", "--preset", tmp_path / "board.json", "--pty", "--link", link, "--duration", "25", "--speed", "25",
                              "--thermal", "soak:35", "--onboard-thermal"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        cli("capture", "--port", link, "--out", capture, "--duration", "3")
    finally:
        assert board.wait(timeout=60) == 0, board.stderr.read()
    # WHEN the archive is decoded through the XTCE document and by gyrofuse decode
    rows, housekeeping = decoded_by_xtce(document, capture)
    expected_rows, expected_housekeeping = decoded_by_gyrofuse(capture, tmp_path)
    # THEN they agree on every sample and every housekeeping field, the conditional ones included
    compare_science(rows, expected_rows)
    hk = compare_housekeeping(housekeeping, expected_housekeeping)
    assert hk["version"] == 3 and hk["model_axes"] == 3 and hk["mounted"] == 1 and hk["thermal"] == 1
    assert len(hk["mounting"]) == hk["n_gyros"] and len(hk["thermal_coeff"]) == 3
