<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Types3" instantiationToken="{9be10fe5-206c-4fcd-af70-84a9d6b470c2}"
    description="One input and one output of each of Float64, Int32, Boolean, String and an Enumeration, each output from its input"
    generationTool="hand-written (tests/c_fmus3)" variableNamingConvention="flat">
  <CoSimulation modelIdentifier="Types3" canHandleVariableCommunicationStepSize="true"
      canGetAndSetFMUState="true" canSerializeFMUState="true" hasEventMode="false"/>
  <UnitDefinitions>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="V"><BaseUnit kg="1" m="2" s="-3" A="-1"/><DisplayUnit name="mV" factor="1000"/></Unit>
    <Unit name="1"/>
  </UnitDefinitions>
  <TypeDefinitions>
    <EnumerationType name="Mode" description="an operating mode">
      <Item name="off" value="1" description="switched off"/>
      <Item name="slow" value="2" description="running slowly"/>
      <Item name="fast" value="3" description="running fast"/>
    </EnumerationType>
  </TypeDefinitions>
  <LogCategories>
    <Category name="logEvents" description="What the model did inside a step."/>
    <Category name="logStatusError" description="Messages with fmi3Error status."/>
  </LogCategories>
  <DefaultExperiment startTime="0.0" stopTime="1.0" stepSize="0.1"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous" unit="s"
        description="simulation time"/>
    <Float64 name="float_in" valueReference="1" causality="input" variability="continuous" start="0.0" unit="V"
        description="Float64 input"/>
    <Float64 name="float_out" valueReference="2" causality="output" variability="continuous" initial="calculated"
        unit="V" displayUnit="mV" description="gain float_in"/>
    <Float64 name="gain" valueReference="3" causality="parameter" variability="tunable" start="1.0" unit="1"
        description="factor from float_in to float_out (may be set between steps)"/>
    <Int32 name="int_in" valueReference="4" causality="input" variability="discrete" start="0"
        description="Int32 input"/>
    <Int32 name="int_out" valueReference="5" causality="output" variability="discrete" initial="calculated"
        description="int_in + int_offset"/>
    <Int32 name="int_offset" valueReference="6" causality="parameter" variability="fixed" start="0"
        description="added to int_out"/>
    <Boolean name="bool_in" valueReference="7" causality="input" variability="discrete" start="false"
        description="Boolean input"/>
    <Boolean name="bool_out" valueReference="8" causality="output" variability="discrete" initial="calculated"
        description="not bool_in"/>
    <String name="string_in" valueReference="9" causality="input" variability="discrete"
        description="String input"><Start value=""/></String>
    <String name="string_out" valueReference="10" causality="output" variability="discrete" initial="calculated"
        description="prefix followed by string_in"/>
    <String name="prefix" valueReference="11" causality="parameter" variability="fixed"
        description="put before string_in in string_out"><Start value=""/></String>
    <Enumeration name="enum_in" valueReference="12" declaredType="Mode" causality="input" variability="discrete"
        start="1" description="Enumeration input"/>
    <Enumeration name="enum_out" valueReference="13" declaredType="Mode" causality="output" variability="discrete"
        initial="calculated" description="enum_in"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="2" dependencies="1"/>
    <Output valueReference="5" dependencies="4"/>
    <Output valueReference="8" dependencies="7"/>
    <Output valueReference="10" dependencies="9"/>
    <Output valueReference="13" dependencies="12"/>
    <InitialUnknown valueReference="2" dependencies="1 3"/>
    <InitialUnknown valueReference="5" dependencies="4 6"/>
    <InitialUnknown valueReference="8" dependencies="7"/>
    <InitialUnknown valueReference="10" dependencies="9 11"/>
    <InitialUnknown valueReference="13" dependencies="12"/>
  </ModelStructure>
</fmiModelDescription>
