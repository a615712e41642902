<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Counter" guid="{72c20f76-e5ed-46b5-8069-ce601386e796}"
    description="Counts periods of simulated time; ends the simulation at t_end (fmi2Discard, fmi2Terminated)"
    generationTool="hand-written (tests/c_fmus)" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="Counter" canHandleVariableCommunicationStepSize="true"
      canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="false" canSerializeFMUstate="false"/>
  <UnitDefinitions>
    <Unit name="s"><BaseUnit s="1"/></Unit>
  </UnitDefinitions>
  <LogCategories>
    <Category name="logEvents" description="Events inside a step (with debug logging on)."/>
    <Category name="logStatusDiscard" description="Messages with fmi2Discard status: the end of the simulation."/>
    <Category name="logStatusError" description="Messages with fmi2Error status."/>
  </LogCategories>
  <DefaultExperiment startTime="0.0" stopTime="10.0" stepSize="0.1"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="count" valueReference="0" causality="output" variability="discrete"
        initial="calculated" description="start_count + number of whole periods since the start time"><Integer/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="start_count" valueReference="1" causality="parameter" variability="fixed"
        initial="exact" description="count at the start time"><Integer start="0"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="period" valueReference="0" causality="parameter" variability="fixed"
        initial="exact" description="simulated time per count (> 0)"><Real start="1.0" unit="s" min="0.0"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="t_end" valueReference="1" causality="parameter" variability="fixed"
        initial="exact" description="the FMU ends the simulation at this time"><Real start="9.0" unit="s"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="1" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="1" dependencies="2"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
