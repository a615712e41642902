<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Carriage" guid="{5b1c6f0e-3d2a-4c8e-9a41-7f0c2e6d9b13}"
    description="DC motor driving a carriage with Coulomb (stiction) and viscous friction; input gain GB = Kf/m"
    generationTool="hand-written (tests/c_plant)" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="Carriage" canHandleVariableCommunicationStepSize="true"
      canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="false" canSerializeFMUstate="false"/>
  <UnitDefinitions>
    <Unit name="A"><BaseUnit A="1"/></Unit>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="kg"><BaseUnit kg="1"/></Unit>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="N/A"><BaseUnit kg="1" m="1" s="-2" A="-1"/></Unit>
    <Unit name="N.s/m"><BaseUnit kg="1" s="-1"/></Unit>
  </UnitDefinitions>
  <LogCategories>
    <Category name="logStatusError" description="Log messages with fmi2Error status."/>
  </LogCategories>
  <DefaultExperiment startTime="0.0" stepSize="0.0001"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="u" valueReference="0" causality="input" variability="continuous"
        description="current command (force Kf u)"><Real start="0.0" unit="A"/></ScalarVariable>
    <!-- 2 --><ScalarVariable name="y" valueReference="1" causality="output" variability="continuous"
        initial="exact" description="measured carriage position (quantised to resolution when > 0)"><Real start="0.0" unit="m"/></ScalarVariable>
    <!-- 3 --><ScalarVariable name="v" valueReference="2" causality="output" variability="continuous"
        initial="exact" description="true carriage speed"><Real start="0.0" unit="m/s"/></ScalarVariable>
    <!-- 4 --><ScalarVariable name="m" valueReference="3" causality="parameter" variability="fixed"
        description="moving mass"><Real start="2.0" unit="kg" min="0.0"/></ScalarVariable>
    <!-- 5 --><ScalarVariable name="Kf" valueReference="4" causality="parameter" variability="fixed"
        description="force constant of motor and transmission"><Real start="20.0" unit="N/A" min="0.0"/></ScalarVariable>
    <!-- 6 --><ScalarVariable name="F_c" valueReference="5" causality="parameter" variability="fixed"
        description="Coulomb friction (also the breakaway force)"><Real start="4.0" unit="N" min="0.0"/></ScalarVariable>
    <!-- 7 --><ScalarVariable name="b" valueReference="6" causality="parameter" variability="fixed"
        description="viscous friction"><Real start="10.0" unit="N.s/m" min="0.0"/></ScalarVariable>
    <!-- 8 --><ScalarVariable name="resolution" valueReference="7" causality="parameter" variability="fixed"
        description="position sensor resolution; 0 = exact"><Real start="0.0" unit="m" min="0.0"/></ScalarVariable>
    <!-- 9 --><ScalarVariable name="substeps" valueReference="0" causality="parameter" variability="fixed"
        description="Euler steps per communication step"><Integer start="10" min="1"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies=""/>
      <Unknown index="3" dependencies=""/>
    </Outputs>
  </ModelStructure>
</fmiModelDescription>
