<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="IntegerSource" guid="{a72b7123-a982-4341-b394-db7619480283}"
    description="Integer outputs only: i1 = floor(t / 0.5 s), i2 = 2 i1"
    generationTool="hand-written (tests/c_fmus)" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="IntegerSource" canHandleVariableCommunicationStepSize="true"
      canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="false" canSerializeFMUstate="false"/>
  <LogCategories>
    <Category name="logEvents" description="Events inside a step (with debug logging on)."/>
    <Category name="logStatusDiscard" description="Messages with fmi2Discard status."/>
    <Category name="logStatusError" description="Messages with fmi2Error status."/>
  </LogCategories>
  <DefaultExperiment startTime="0.0" stopTime="3.0" stepSize="0.1"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="i1" valueReference="0" causality="output" variability="discrete"
        initial="calculated" description="whole half seconds of time: floor(t / 0.5 s)"><Integer/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="i2" valueReference="1" causality="output" variability="discrete"
        initial="calculated" description="2 i1"><Integer/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="1" dependencies=""/>
      <Unknown index="2" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="1" dependencies=""/>
      <Unknown index="2" dependencies=""/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
