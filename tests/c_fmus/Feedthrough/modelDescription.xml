<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Feedthrough" guid="{e77da07b-d131-4e1e-86b9-cde111689746}"
    description="y = k u + b: direct feed-through from input to output, at initialisation too"
    generationTool="hand-written (tests/c_fmus)" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="Feedthrough" canHandleVariableCommunicationStepSize="true"
      canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="false" canSerializeFMUstate="false"/>
  <UnitDefinitions>
    <Unit name="V"><BaseUnit kg="1" m="2" s="-3" A="-1"/></Unit>
    <Unit name="1"/>
  </UnitDefinitions>
  <LogCategories>
    <Category name="logEvents" description="Events inside a step (with debug logging on)."/>
    <Category name="logStatusDiscard" description="Messages with fmi2Discard status."/>
    <Category name="logStatusError" description="Messages with fmi2Error status."/>
  </LogCategories>
  <DefaultExperiment startTime="0.0" stopTime="1.0" stepSize="0.1"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="u" valueReference="0" causality="input" variability="continuous"
        description="input"><Real start="0.0" unit="V"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="y" valueReference="1" causality="output" variability="continuous"
        initial="calculated" description="k u + b"><Real unit="V"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="k" valueReference="2" causality="parameter" variability="fixed"
        initial="exact" description="gain from u to y"><Real start="1.0" unit="1"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="b" valueReference="3" causality="parameter" variability="fixed"
        initial="exact" description="bias added to y"><Real start="0.0" unit="V"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies="1"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="2" dependencies="1 3 4"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
