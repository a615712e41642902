<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="BouncingBall" guid="{0df1483a-514a-4078-970f-a1d4486efe19}"
    description="A ball dropped from h0 bouncing on the floor with restitution e; bounces located inside the steps"
    generationTool="hand-written (tests/c_fmus)" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="BouncingBall" canHandleVariableCommunicationStepSize="true"
      canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="false" canSerializeFMUstate="false"/>
  <UnitDefinitions>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="m/s2"><BaseUnit m="1" s="-2"/></Unit>
    <Unit name="1"/>
  </UnitDefinitions>
  <LogCategories>
    <Category name="logEvents" description="Each bounce and the rest (with debug logging on)."/>
    <Category name="logStatusDiscard" description="Messages with fmi2Discard status."/>
    <Category name="logStatusError" description="Messages with fmi2Error status."/>
  </LogCategories>
  <DefaultExperiment startTime="0.0" stopTime="3.0" stepSize="0.01"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="h" valueReference="0" causality="output" variability="continuous"
        initial="calculated" description="height above the floor"><Real unit="m"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="v" valueReference="1" causality="output" variability="continuous"
        initial="calculated" description="vertical speed (up is positive)"><Real unit="m/s"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="bounces" valueReference="0" causality="output" variability="discrete"
        initial="calculated" description="number of bounces so far"><Integer/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="h0" valueReference="2" causality="parameter" variability="fixed"
        initial="exact" description="height at the start, at rest"><Real start="1.0" unit="m" min="0.0"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="e" valueReference="3" causality="parameter" variability="fixed"
        initial="exact" description="coefficient of restitution: rebound speed / impact speed"><Real start="0.7" unit="1" min="0.0" max="1.0"/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="g" valueReference="4" causality="parameter" variability="fixed"
        initial="exact" description="gravitational acceleration (> 0)"><Real start="9.81" unit="m/s2" min="0.0"/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="v_min" valueReference="5" causality="parameter" variability="fixed"
        initial="exact" description="a ball that rebounds slower than this stays at rest (> 0)"><Real start="0.001" unit="m/s" min="0.0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="1" dependencies=""/>
      <Unknown index="2" dependencies=""/>
      <Unknown index="3" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="1" dependencies="4"/>
      <Unknown index="2" dependencies=""/>
      <Unknown index="3" dependencies=""/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
