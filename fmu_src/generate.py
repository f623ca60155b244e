"""Generate modelDescription.xml (FMI 2.0 or 3.0) and the C variable tables from `variables.VARIABLES`.

Pure text generation, no compiler: `fmu_src.build` calls `generate()` and compiles the result.
The GUID (FMI 3: the instantiationToken) is a hash of everything that goes into the binary, so a
changed source is a new GUID. Both FMI versions share variables.h/.c, instance.c and model.c; only
the thin API layer fmi2.c or fmi3.c and the XML differ.
"""

import hashlib
import uuid
from pathlib import Path

from . import variables as V

SOURCE_DIR = Path(__file__).resolve().parent
FMI_VERSIONS = (2, 3)
_SHARED = ("instance.c", "instance.h", "model.c", "model.h")


def quoteattr(text: str) -> str:
    """`text` as a quoted XML attribute value, as `xml.sax.saxutils.quoteattr` writes it (the tests
    hold the two to each other), without that module, which imports urllib, http and ssl: ~60 ms of
    every bridge's start, which generates the sources to find its FMU in the cache."""
    text = text.replace("&", "&amp;").replace(">", "&gt;").replace("<", "&lt;")
    text = text.replace("\n", "&#10;").replace("\r", "&#13;").replace("\t", "&#9;")
    if '"' not in text:
        return f'"{text}"'
    if "'" not in text:
        return f"'{text}'"
    return '"' + text.replace('"', "&quot;") + '"'


def c_sources(fmi: int = 2) -> tuple[str, ...]:
    """The translation units of an FMI `fmi` build, in compile order."""
    return (f"fmi{fmi}.c", "instance.c", "model.c", "variables.c")


def _handwritten(fmi: int) -> tuple[str, ...]:
    return (f"fmi{fmi}.c", *_SHARED)

GENERATION_TOOL = "uuv-cosim"

# SI base-unit exponents of every unit the table uses (FMI 2 <UnitDefinitions>).
_UNITS = {
    "m": {"m": 1}, "s": {"s": 1}, "kg": {"kg": 1}, "rad": {"rad": 1}, "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2}, "m/s": {"m": 1, "s": -1}, "rad/s": {"rad": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2}, "rad/s2": {"rad": 1, "s": -2}, "1/s": {"s": -1},
    "N/s": {"kg": 1, "m": 1, "s": -3},
    "kg.m2": {"kg": 1, "m": 2}, "N.s/m": {"kg": 1, "s": -1}, "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "N.s2/m2": {"kg": 1, "m": -1}, "N.m.s2/rad2": {"kg": 1, "m": 2, "rad": -2},
}
_LOG_CATEGORIES = {
    "logStatusError": "errors: invalid parameters, refused inputs, failed steps (always logged)",
    "logStatusWarning": "warnings",
    "logEvents": "calls of the FMI interface (with debug logging on)",
}


def _num(x: float) -> str:
    return repr(float(x))


def _attributes(pairs: dict) -> str:
    return " ".join(f'{k}="{v}"' for k, v in pairs.items())


def _scalar_variable(index: int, v: V.Variable) -> str:
    attrs = [f'name={quoteattr(v.name)}', f'valueReference="{index}"', f'causality="{v.causality}"',
             f'variability="{v.variability}"']
    if v.initial:
        attrs.append(f'initial="{v.initial}"')
    attrs.append(f'description={quoteattr(v.description)}')
    type_attrs = []
    if v.start is not None:
        type_attrs.append(f'start="{_num(v.start)}"')
    if v.type == "Real":
        if v.unit and v.unit != "1":
            type_attrs.append(f'unit="{v.unit}"')
        if v.nominal is not None:
            type_attrs.append(f'nominal="{_num(v.nominal)}"')
        if v.min is not None:
            type_attrs.append(f'min="{_num(v.min)}"')
        if v.derivative_of:
            type_attrs.append(f'derivative="{V.VR[v.derivative_of] + 1}"')
    return (f'    <ScalarVariable {" ".join(attrs)}>\n'
            f'      <{v.type} {" ".join(type_attrs)}/>\n'.replace(" />", "/>") +
            "    </ScalarVariable>")


def _structure() -> tuple[list[int], list[int], list[int]]:
    """Value references of the outputs, the state derivatives (in state order) and the initial unknowns."""
    outputs = [i for i, v in enumerate(V.VARIABLES) if v.causality == "output"]
    derivatives = sorted((i for i, v in enumerate(V.VARIABLES) if v.derivative_of),
                         key=lambda i: V.VR[V.VARIABLES[i].derivative_of])
    initial_unknowns = [i for i, v in enumerate(V.VARIABLES)
                        if v.initial == "calculated" and (v.causality == "output" or v.derivative_of)]
    return outputs, derivatives, initial_unknowns


def _units() -> str:
    return "\n".join(f'    <Unit name="{name}"><BaseUnit {_attributes(exps)}/></Unit>' for name, exps in _UNITS.items())


def _categories() -> str:
    return "\n".join(f'    <Category name="{n}" description={quoteattr(d)}/>' for n, d in _LOG_CATEGORIES.items())


def model_description(guid: str, fmi: int = 2) -> str:
    """modelDescription.xml for FMI `fmi` (2 or 3)."""
    return _model_description_fmi3(guid) if fmi == 3 else _model_description_fmi2(guid)


def _model_description_fmi2(guid: str) -> str:
    source_files = "".join(f'\n      <File name="{f}"/>' for f in c_sources(2))
    capabilities = ('canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="true" '
                    'canSerializeFMUstate="true"')
    variables = "\n".join(_scalar_variable(i, v) for i, v in enumerate(V.VARIABLES))
    outputs, derivatives, initial_unknowns = _structure()

    def unknowns(vrs):  # FMI 2 refers to a variable by its 1-based position in <ModelVariables>
        return "\n".join(f'      <Unknown index="{vr + 1}"/>' for vr in vrs)

    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="{V.MODEL_NAME}"
  guid="{guid}"
  description={quoteattr(V.MODEL_DESCRIPTION)}
  generationTool="{GENERATION_TOOL}"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">
  <ModelExchange modelIdentifier="{V.MODEL_IDENTIFIER}" {capabilities}>
    <SourceFiles>{source_files}
    </SourceFiles>
  </ModelExchange>
  <CoSimulation modelIdentifier="{V.MODEL_IDENTIFIER}" canHandleVariableCommunicationStepSize="true" {capabilities}>
    <SourceFiles>{source_files}
    </SourceFiles>
  </CoSimulation>
  <UnitDefinitions>
{_units()}
  </UnitDefinitions>
  <LogCategories>
{_categories()}
  </LogCategories>
  <DefaultExperiment startTime="0.0" stopTime="10.0" stepSize="0.01"/>
  <ModelVariables>
{variables}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
{unknowns(outputs)}
    </Outputs>
    <Derivatives>
{unknowns(derivatives)}
    </Derivatives>
    <InitialUnknowns>
{unknowns(initial_unknowns)}
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


_FMI3_TYPES = {"Real": "Float64", "Integer": "Int32"}


def _variable_fmi3(vr: int, v: V.Variable) -> str:
    attrs = {"name": quoteattr(v.name), "valueReference": f'"{vr}"', "description": quoteattr(v.description),
             "causality": f'"{v.causality}"', "variability": f'"{v.variability}"'}
    if v.initial:
        attrs["initial"] = f'"{v.initial}"'
    if v.type == "Real":
        if v.unit and v.unit != "1":
            attrs["unit"] = f'"{v.unit}"'
        if v.min is not None:
            attrs["min"] = f'"{_num(v.min)}"'
        if v.nominal is not None:
            attrs["nominal"] = f'"{_num(v.nominal)}"'
    if v.start is not None:
        attrs["start"] = f'"{_num(v.start)}"'
    if v.derivative_of:
        attrs["derivative"] = f'"{V.VR[v.derivative_of]}"'  # FMI 3 refers by value reference
    return f'    <{_FMI3_TYPES[v.type]} {" ".join(f"{k}={x}" for k, x in attrs.items())}/>'


def _model_description_fmi3(guid: str) -> str:
    capabilities = 'canGetAndSetFMUState="true" canSerializeFMUState="true"'
    variables = "\n".join([_variable_fmi3(V.TIME_VR, V.TIME), *(_variable_fmi3(i, v) for i, v in enumerate(V.VARIABLES))])
    outputs, derivatives, initial_unknowns = _structure()
    structure = "\n".join([*(f'    <Output valueReference="{vr}"/>' for vr in outputs),
                           *(f'    <ContinuousStateDerivative valueReference="{vr}"/>' for vr in derivatives),
                           *(f'    <InitialUnknown valueReference="{vr}"/>' for vr in initial_unknowns)])
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="3.0"
  modelName="{V.MODEL_NAME}"
  instantiationToken="{guid}"
  description={quoteattr(V.MODEL_DESCRIPTION)}
  generationTool="{GENERATION_TOOL}"
  variableNamingConvention="flat">
  <ModelExchange modelIdentifier="{V.MODEL_IDENTIFIER}" {capabilities}/>
  <CoSimulation modelIdentifier="{V.MODEL_IDENTIFIER}" canHandleVariableCommunicationStepSize="true" {capabilities}/>
  <UnitDefinitions>
{_units()}
  </UnitDefinitions>
  <LogCategories>
{_categories()}
  </LogCategories>
  <DefaultExperiment startTime="0.0" stopTime="10.0" stepSize="0.01"/>
  <ModelVariables>
{variables}
  </ModelVariables>
  <ModelStructure>
{structure}
  </ModelStructure>
</fmiModelDescription>
"""


def build_description() -> str:
    """FMI 3's sources/buildDescription.xml: what to compile (FMI 2 lists it in <SourceFiles>)."""
    files = "\n".join(f'      <SourceFile name="{f}"/>' for f in c_sources(3))
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiBuildDescription fmiVersion="3.0">
  <BuildConfiguration modelIdentifier="{V.MODEL_IDENTIFIER}">
    <SourceFileSet language="C99">
{files}
    </SourceFileSet>
  </BuildConfiguration>
</fmiBuildDescription>
"""


def _c_array(ctype: str, name: str, values, size: str) -> str:
    body = ",\n".join(f"    {x}" for x in values)
    return f"const {ctype} {name}[{size}] = {{\n{body}\n}};\n"


def variables_header(guid: str) -> str:
    enum = ",\n".join(f"    {v.c_name} = {i}" for i, v in enumerate(V.VARIABLES))
    errors = "\n".join(f"#define {k} {code} /* {doc} */" for k, (code, doc) in V.ERROR_CODES.items())
    blocks = "\n".join(f"#define IX_{k} {V.STATES.index(names[0])} /* {' '.join(names)} */"
                       for k, names in V.STATE_BLOCKS.items())
    return f"""/* Generated by fmu_src/generate.py from fmu_src/variables.py: do not edit. */
#ifndef UUV_VARIABLES_H
#define UUV_VARIABLES_H

#define MODEL_IDENTIFIER_STRING "{V.MODEL_IDENTIFIER}"
#define MODEL_GUID "{guid}"
#define N_VARIABLES {len(V.VARIABLES)}
#define VR_TIME {V.TIME_VR} /* the independent variable (declared in FMI 3 only) */
#define N_REALS {len(V.REALS)}
#define N_STATES {len(V.STATES)}
#define N_DOF {len(V.AXES)} /* {" ".join(V.AXES)} */
#define N_THRUSTERS {V.N_THRUSTERS} /* thrust_cmd_1.. in, thrust_1.. states */
#define N_TABLE {V.N_TABLE} /* points of the thrust table */

/* blocks of the state vector x (= the first N_STATES value references) */
{blocks}

/* value references */
enum {{
{enum}
}};

{errors}

/* who may set a Real, and when */
enum {{ SET_NEVER = 0, SET_BEFORE_INIT_END = 1, SET_ALWAYS = 2 }};

extern const double REAL_START[N_REALS];
extern const unsigned char REAL_SETTABLE[N_REALS];
extern const double STATE_NOMINAL[N_STATES];
extern const unsigned STATE_DERIVATIVE[N_STATES]; /* value reference of each state's derivative */
extern const char *const VARIABLE_NAME[N_VARIABLES];

#endif
"""


def _settable(v: V.Variable) -> str:
    if v.causality == "input":
        return "SET_ALWAYS"
    if v.initial == "exact":
        return "SET_BEFORE_INIT_END"
    return "SET_NEVER"


def variables_source() -> str:
    starts = [f"{_num(v.start if v.start is not None else 0.0)} /* {v.name} */" for v in V.REALS]
    settable = [f"{_settable(v)} /* {v.name} */" for v in V.REALS]
    nominals = [f"{_num(V.VARIABLES[V.VR[s]].nominal)} /* {s} */" for s in V.STATES]
    derivative_of = {v.derivative_of: v for v in V.VARIABLES if v.derivative_of}
    derivatives = [f"{derivative_of[s].c_name} /* d{s}/dt */" for s in V.STATES]
    names = [f'"{v.name}"' for v in V.VARIABLES]
    return ("/* Generated by fmu_src/generate.py from fmu_src/variables.py: do not edit. */\n"
            '#include "variables.h"\n\n'
            + _c_array("double", "REAL_START", starts, "N_REALS")
            + _c_array("unsigned char", "REAL_SETTABLE", settable, "N_REALS")
            + _c_array("double", "STATE_NOMINAL", nominals, "N_STATES")
            + _c_array("unsigned", "STATE_DERIVATIVE", derivatives, "N_STATES")
            + _c_array("char *const", "VARIABLE_NAME", names, "N_VARIABLES"))


def generate(fmi: int = 2) -> dict[str, str]:
    """All generated and hand-written files of an FMI `fmi` FMU by name, with a content-derived GUID;
    modelDescription.xml goes to the archive's root, everything else to sources/."""
    if fmi not in FMI_VERSIONS:
        raise ValueError(f"FMI version {fmi!r} is not built here; choose one of {', '.join(map(str, FMI_VERSIONS))}")
    files = {name: (SOURCE_DIR / name).read_text() for name in _handwritten(fmi)}
    if fmi == 3:
        files["buildDescription.xml"] = build_description()
    digest = hashlib.sha256()
    for name in sorted(files):
        digest.update(name.encode() + b"\0" + files[name].encode() + b"\0")
    digest.update(variables_source().encode() + variables_header("").encode() + model_description("", fmi).encode())
    guid = "{" + str(uuid.UUID(bytes=digest.digest()[:16], version=4)) + "}"
    return {**files, "variables.h": variables_header(guid), "variables.c": variables_source(),
            "modelDescription.xml": model_description(guid, fmi)}
