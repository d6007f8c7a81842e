<?xml version="1.0" encoding="utf-8"?>
<!-- plastic_and_clay_room.xml with fitted materials replaced by phongval_phong (classic): blue_plastic, clay, walls -->
<scene version="3.0.0">
    <path value="../../reference_scenes" />
    <integrator type="path">
        <integer name="max_depth" value="6" />
    </integrator>
    <sensor type="perspective">
        <float name="fov" value="65" />
        <transform name="to_world">
            <lookat origin="0, 2, 2.9" target="0, 0.9, 0" up="0, 1, 0" />
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="2048" />
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="320" />
            <integer name="height" value="240" />
            <rfilter type="box" />
        </film>
    </sensor>
    <bsdf type="twosided" id="walls">
        <bsdf type="phongval_phong">
            <rgb name="k_d" value="0.1909859392993735, 0.1909859392993735, 0.1909859392993735" />
            <rgb name="k_s" value="0.0, 0.0, 0.0" />
            <float name="n" value="1.0" />
            <string name="variant" value="classic" />
        </bsdf>
    </bsdf>
    <shape type="cube" id="room">
        <transform name="to_world">
            <scale x="3" y="2" z="3" />
            <translate y="2" />
        </transform>
        <ref id="walls" />
    </shape>
    <bsdf type="phongval_phong" id="clay">
        <rgb name="k_d" value="0.22281691653410393, 0.15915494309189535, 0.09549296964968675" />
        <rgb name="k_s" value="0.0, 0.0, 0.0" />
        <float name="n" value="1.0" />
        <string name="variant" value="classic" />
    </bsdf>
    <shape type="sphere" id="clay_ball">
        <point name="center" value="-0.95, 0.7, 0" />
        <float name="radius" value="0.7" />
        <ref id="clay" />
    </shape>
    <bsdf type="phongval_phong" id="blue_plastic">
        <rgb name="k_d" value="0.11695103743420916, 0.1581757336958465, 0.28093678757269697" />
        <rgb name="k_s" value="0.13953704356030552, 0.1442964625084018, 0.15831004575085728" />
        <float name="n" value="13.544081779723708" />
        <string name="variant" value="classic" />
    </bsdf>
    <shape type="sphere" id="plastic_ball">
        <point name="center" value="0.95, 0.7, 0" />
        <float name="radius" value="0.7" />
        <ref id="blue_plastic" />
    </shape>
    <emitter type="point" id="lamp">
        <point name="position" value="0.5, 3.5, 1.5" />
        <rgb name="intensity" value="20, 20, 20" />
    </emitter>
</scene>
