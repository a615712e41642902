<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="TypesPassThrough" guid="{504b8db8-a24f-4fb0-9f27-b8d4b66e2f91}"
    description="One input and one output of every FMI 2.0 type (Real, Integer, Boolean, String, Enumeration), each output from its input"
    generationTool="hand-written (tests/c_fmus)" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="TypesPassThrough" canHandleVariableCommunicationStepSize="true"
      canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="false" canSerializeFMUstate="false"/>
  <UnitDefinitions>
    <Unit name="V"><BaseUnit kg="1" m="2" s="-3" A="-1"/></Unit>
    <Unit name="V.s"><BaseUnit kg="1" m="2" s="-2" A="-1"/></Unit>
    <Unit name="1"/>
  </UnitDefinitions>
  <TypeDefinitions>
    <SimpleType name="Mode" description="an operating mode">
      <Enumeration>
        <Item name="off" value="1" description="switched off"/>
        <Item name="slow" value="2" description="running slowly"/>
        <Item name="fast" value="3" description="running fast"/>
      </Enumeration>
    </SimpleType>
  </TypeDefinitions>
  <LogCategories>
    <Category name="logEvents" description="Events inside a step (with debug logging on)."/>
    <Category name="logStatusDiscard" description="Messages with fmi2Discard status."/>
    <Category name="logStatusError" description="Messages with fmi2Error status."/>
  </LogCategories>
  <DefaultExperiment startTime="0.0" stopTime="1.0" stepSize="0.1"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="real_in" valueReference="0" causality="input" variability="continuous"
        description="Real input"><Real start="0.0" unit="V" min="-10.0" max="10.0"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="real_out" valueReference="1" causality="output" variability="continuous"
        initial="calculated" description="gain real_in + offset"><Real unit="V"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="gain" valueReference="2" causality="parameter" variability="tunable"
        initial="exact" description="factor from real_in to real_out (may be set between steps)"><Real start="1.0" unit="1"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="offset" valueReference="3" causality="parameter" variability="fixed"
        initial="exact" description="added to real_out"><Real start="0.0" unit="V"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="x_exact" valueReference="4" causality="output" variability="continuous"
        initial="exact" description="integral of e real_in from its start value (which a host may set)"><Real start="0.0" unit="V.s"/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="e" valueReference="5" causality="parameter" variability="fixed"
        initial="exact" description="factor of real_in in dx_exact/dt"><Real start="1.0" unit="1" min="0.5" max="2.0"/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="int_in" valueReference="0" causality="input" variability="discrete"
        description="Integer input"><Integer start="0"/></ScalarVariable>
    <!-- 8 --><ScalarVariable name="int_out" valueReference="1" causality="output" variability="discrete"
        initial="calculated" description="int_in + int_offset"><Integer/></ScalarVariable>
    <!-- 9 --><ScalarVariable name="int_offset" valueReference="2" causality="parameter" variability="fixed"
        initial="exact" description="added to int_out"><Integer start="0"/></ScalarVariable>
    <!-- 10 --><ScalarVariable name="enum_in" valueReference="3" causality="input" variability="discrete"
        description="Enumeration input"><Enumeration declaredType="Mode" start="1"/></ScalarVariable>
    <!-- 11 --><ScalarVariable name="enum_out" valueReference="4" causality="output" variability="discrete"
        initial="calculated" description="enum_in"><Enumeration declaredType="Mode"/></ScalarVariable>
    <!-- 12 --><ScalarVariable name="bool_in" valueReference="0" causality="input" variability="discrete"
        description="Boolean input"><Boolean start="false"/></ScalarVariable>
    <!-- 13 --><ScalarVariable name="bool_out" valueReference="1" causality="output" variability="discrete"
        initial="calculated" description="bool_in, negated when invert"><Boolean/></ScalarVariable>
    <!-- 14 --><ScalarVariable name="invert" valueReference="2" causality="parameter" variability="fixed"
        initial="exact" description="negate bool_out"><Boolean start="false"/></ScalarVariable>
    <!-- 15 --><ScalarVariable name="string_in" valueReference="0" causality="input" variability="discrete"
        description="String input"><String start=""/></ScalarVariable>
    <!-- 16 --><ScalarVariable name="string_out" valueReference="1" causality="output" variability="discrete"
        initial="calculated" description="prefix followed by string_in"><String/></ScalarVariable>
    <!-- 17 --><ScalarVariable name="prefix" valueReference="2" causality="parameter" variability="fixed"
        initial="exact" description="put before string_in in string_out"><String start=""/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies="1"/>
      <Unknown index="5" dependencies=""/>
      <Unknown index="8" dependencies="7"/>
      <Unknown index="11" dependencies="10"/>
      <Unknown index="13" dependencies="12"/>
      <Unknown index="16" dependencies="15"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="2" dependencies="1 3 4"/>
      <Unknown index="8" dependencies="7 9"/>
      <Unknown index="11" dependencies="10"/>
      <Unknown index="13" dependencies="12 14"/>
      <Unknown index="16" dependencies="15 17"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
