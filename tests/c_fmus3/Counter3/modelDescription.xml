<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Counter3" instantiationToken="{130619da-9800-4a6e-9d52-1c011e132c0d}"
    description="Counts periods of simulated time; ends the simulation at t_end (terminateSimulation)"
    generationTool="hand-written (tests/c_fmus3)" variableNamingConvention="flat">
  <CoSimulation modelIdentifier="Counter3" canHandleVariableCommunicationStepSize="true"
      canGetAndSetFMUState="true" canSerializeFMUState="true" hasEventMode="false"
      mightReturnEarlyFromDoStep="true"/>
  <UnitDefinitions>
    <Unit name="s"><BaseUnit s="1"/></Unit>
  </UnitDefinitions>
  <LogCategories>
    <Category name="logEvents" description="The end of the simulation at t_end."/>
    <Category name="logStatusError" description="Messages with fmi3Error status."/>
  </LogCategories>
  <DefaultExperiment startTime="0.0" stopTime="10.0" stepSize="0.1"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous" unit="s"
        description="simulation time"/>
    <Int32 name="count" valueReference="1" causality="output" variability="discrete" initial="calculated"
        description="start_count + number of whole periods since the start time"/>
    <Int32 name="start_count" valueReference="2" causality="parameter" variability="fixed" start="0"
        description="count at the start time"/>
    <Float64 name="period" valueReference="3" causality="parameter" variability="fixed" start="1.0" unit="s"
        min="0.0" description="simulated time per count (> 0)"/>
    <Float64 name="t_end" valueReference="4" causality="parameter" variability="fixed" start="9.0" unit="s"
        description="the FMU ends the simulation at this time"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="1" dependencies=""/>
    <InitialUnknown valueReference="1" dependencies="2 3"/>
  </ModelStructure>
</fmiModelDescription>
