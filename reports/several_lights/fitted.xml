<?xml version="1.0" encoding="utf-8"?>
<!-- several_lights.xml with fitted materials replaced by phongval_phong (classic): clay, floor_white, plastic -->
<scene version="3.0.0">
    <path value="../../reference_scenes" />
    <integrator type="direct" />
    <sensor type="perspective">
        <float name="fov" value="40" />
        <transform name="to_world">
            <lookat origin="0, 2.5, 6" target="0, 0.8, 0" up="0, 1, 0" />
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="64" />
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="160" />
            <integer name="height" value="120" />
            <rfilter type="box" />
        </film>
    </sensor>
    <bsdf type="phongval_phong" id="floor_white">
        <rgb name="k_d" value="0.15915541950126078, 0.15915541475327488, 0.1591554143441054" />
        <rgb name="k_s" value="0.0, 0.0, 0.0" />
        <float name="n" value="1.0" />
        <string name="variant" value="classic" />
    </bsdf>
    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <rotate x="1" angle="-90" />
            <scale value="6" />
        </transform>
        <ref id="floor_white" />
    </shape>
    <bsdf type="phongval_phong" id="clay">
        <rgb name="k_d" value="0.2228127490629986, 0.15915235688803853, 0.09549163177434" />
        <rgb name="k_s" value="0.0, 0.0, 0.0" />
        <float name="n" value="1.0" />
        <string name="variant" value="classic" />
    </bsdf>
    <bsdf type="phongval_phong" id="plastic">
        <rgb name="k_d" value="0.05877725715413151, 0.14745812355646484, 0.08830754542259873" />
        <rgb name="k_s" value="0.34466219170520673, 0.35866570819658994, 0.34940288868129776" />
        <float name="n" value="50.50634531849762" />
        <string name="variant" value="classic" />
    </bsdf>
    <shape type="sphere" id="left">
        <point name="center" value="-1.2, 1, 0" />
        <float name="radius" value="0.9" />
        <ref id="clay" />
    </shape>
    <shape type="sphere" id="right">
        <point name="center" value="1.2, 1, 0" />
        <float name="radius" value="0.9" />
        <ref id="plastic" />
    </shape>
    <emitter type="point" id="lamp">
        <point name="position" value="-2, 5, 3" />
        <rgb name="intensity" value="30, 30, 30" />
    </emitter>
    <emitter type="spot" id="spot">
        <transform name="to_world">
            <lookat origin="1, 6, 3" target="0, 0.5, 0" />
        </transform>
        <rgb name="intensity" value="120, 120, 120" />
        <float name="cutoff_angle" value="30" />
        <float name="beam_width" value="20" />
    </emitter>
    <emitter type="directional" id="sun">
        <vector name="direction" value="0.5, -1, -0.4" />
        <rgb name="irradiance" value="0.8, 0.8, 0.8" />
    </emitter>
</scene>
