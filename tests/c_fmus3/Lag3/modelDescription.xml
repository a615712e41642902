<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Lag3" instantiationToken="{3de0390f-52fd-4854-89fb-abc1c9e6dda1}"
    description="First-order lag tau dy/dt = k u - y, integrated exactly over each step (u held)"
    generationTool="hand-written (tests/c_fmus3)" variableNamingConvention="flat">
  <CoSimulation modelIdentifier="Lag3" canHandleVariableCommunicationStepSize="true"
      canGetAndSetFMUState="true" canSerializeFMUState="true" hasEventMode="false"/>
  <UnitDefinitions>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="V"><BaseUnit kg="1" m="2" s="-3" A="-1"/></Unit>
    <Unit name="m"><BaseUnit m="1"/><DisplayUnit name="mm" factor="1000"/></Unit>
    <Unit name="m/V"><BaseUnit kg="-1" m="-1" s="3" A="1"/></Unit>
  </UnitDefinitions>
  <LogCategories>
    <Category name="logEvents" description="What the model did inside a step."/>
    <Category name="logStatusError" description="Messages with fmi3Error status."/>
  </LogCategories>
  <DefaultExperiment startTime="0.0" stopTime="1.0" stepSize="0.01"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous" unit="s"
        description="simulation time"/>
    <Float64 name="u" valueReference="1" causality="input" variability="continuous" start="0.0" unit="V"
        description="input, held over each communication step"/>
    <Float64 name="y" valueReference="2" causality="output" variability="continuous" initial="calculated"
        unit="m" displayUnit="mm" description="output: the lag's state"/>
    <Float64 name="k" valueReference="3" causality="parameter" variability="tunable" start="1.0" unit="m/V"
        description="gain (may be set between steps)"/>
    <Float64 name="tau" valueReference="4" causality="parameter" variability="fixed" start="1.0" unit="s"
        description="time constant (> 0)"/>
    <Float64 name="y0" valueReference="5" causality="parameter" variability="fixed" start="0.0" unit="m"
        description="y at the start time"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="2" dependencies=""/>
    <InitialUnknown valueReference="2" dependencies="5"/>
  </ModelStructure>
</fmiModelDescription>
